"""Parquet layout of the contacts artifact: schema, shard writer and a zero-copy reader.

Each shard holds ``contacts.parquet`` (one row per accepted configuration, vector columns as
fixed-size lists) and ``meta.json`` (hand, action layout, finger names, scene params, schema
version). :func:`read_contacts` concatenates the shards of an artifact into one
``pyarrow.Table``; :func:`to_numpy` views its columns as numpy arrays without copying.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

__all__ = [
    "META_FILE",
    "SCHEMA_VERSION",
    "TABLE_FILE",
    "ContactsTableError",
    "read_contacts",
    "read_meta",
    "schema",
    "to_numpy",
    "write_contacts",
]

TABLE_FILE = "contacts.parquet"
META_FILE = "meta.json"
SCHEMA_VERSION = 2  # 2: closure_quality
N_FINGERS = 5


class ContactsTableError(ValueError):
    """A contacts artifact shard is missing files or has the wrong layout."""


def _vec(n: int, t: pa.DataType | None = None) -> pa.DataType:
    return pa.list_(pa.float64() if t is None else t, n)


def schema(n_action: int, n_joints: int, n_fingers: int = N_FINGERS) -> pa.Schema:
    """The table schema for a hand with ``n_action`` action dims and ``n_joints`` finger joints."""
    f = n_fingers
    return pa.schema(
        [
            ("config_id", pa.int64()),
            ("object_id", pa.string()),
            ("mode", pa.string()),
            (
                "hand_q",
                _vec(n_action),
            ),  # action order: wrist (3 slides [m], 3 hinges [rad]), fingers
            ("finger_q", _vec(n_joints)),  # finger joints in spec.finger_joints order [rad]
            ("object_pose", _vec(7)),  # pos [m] + quat wxyz, world
            ("in_contact", _vec(f, pa.bool_())),
            ("contact_point_obj", _vec(f, _vec(3))),  # object frame [m]
            ("contact_normal_obj", _vec(f, _vec(3))),  # outward, object frame
            ("surface_distance", _vec(f)),  # signed pad-surface distance [m]
            ("pad_uv", _vec(f, _vec(2))),  # pad frame [m]
            ("residual", pa.float64()),  # largest pad-target distance after IK [m]
            ("iterations", pa.int32()),  # IK iterations + repair steps
            ("max_depth", pa.float64()),  # deepest non-pad penetration into object/table [m]
            # force-closure epsilon of the contacting pads (0: not in force closure)
            ("closure_quality", pa.float64()),
        ]
    )


def _nested(values: np.ndarray, typ: pa.DataType) -> pa.Array:
    """A (N, a[, b]) numpy array as a fixed-size-list arrow array (no per-row Python)."""
    values = np.ascontiguousarray(values)
    flat = pa.array(values.reshape(-1), type=_leaf(typ))
    for size in reversed(values.shape[1:]):
        flat = pa.FixedSizeListArray.from_arrays(flat, size)
    return flat.cast(typ)


def _leaf(typ: pa.DataType) -> pa.DataType:
    while pa.types.is_fixed_size_list(typ):
        typ = typ.value_type
    return typ


def write_contacts(out_dir: Path, rows: Mapping[str, np.ndarray], meta: Mapping[str, Any]) -> int:
    """Write one shard's table and meta.

    Args:
        out_dir: the shard directory.
        rows: column name -> numpy array with the row axis first (every schema column).
        meta: JSON-ready facts (must hold ``n_action`` and ``n_joints``).

    Returns:
        Rows written.
    """
    n_fingers = len(meta["fingers"]) if "fingers" in meta else N_FINGERS
    sch = schema(int(meta["n_action"]), int(meta["n_joints"]), n_fingers)
    missing = [n for n in sch.names if n not in rows]
    if missing:
        raise ContactsTableError(f"contacts rows lack columns {missing}; schema: {sch.names}")
    arrays = []
    for fld in sch:
        value = rows[fld.name]
        if pa.types.is_fixed_size_list(fld.type):
            arrays.append(_nested(np.asarray(value), fld.type))
        else:
            arrays.append(
                pa.array(
                    np.asarray(value).tolist() if fld.type == pa.string() else np.asarray(value),
                    type=fld.type,
                )
            )
    table = pa.Table.from_arrays(arrays, schema=sch)
    pq.write_table(table, out_dir / TABLE_FILE)
    full = {"schema_version": SCHEMA_VERSION, **meta}
    (out_dir / META_FILE).write_text(json.dumps(full, indent=2, sort_keys=True))
    return table.num_rows


def read_meta(shard_dir: Path) -> dict[str, Any]:
    """The meta of one shard (checks the schema version)."""
    path = Path(shard_dir) / META_FILE
    if not path.is_file():
        raise ContactsTableError(f"contacts shard {str(shard_dir)!r} has no {META_FILE}")
    meta = json.loads(path.read_text())
    if meta.get("schema_version") != SCHEMA_VERSION:
        raise ContactsTableError(
            f"{str(path)!r}: schema_version {meta.get('schema_version')!r}, expected "
            f"{SCHEMA_VERSION}"
        )
    return meta


def read_contacts(shard_dirs: Sequence[Path]) -> pa.Table:
    """All rows of a contacts artifact, in shard order (global config order).

    Args:
        shard_dirs: the artifact's shard directories (e.g. ``UpstreamView.shard_dirs``).
    """
    if not shard_dirs:
        raise ContactsTableError("no contacts shards given")
    tables = []
    for d in shard_dirs:
        read_meta(d)
        path = Path(d) / TABLE_FILE
        if not path.is_file():
            raise ContactsTableError(f"contacts shard {str(d)!r} has no {TABLE_FILE}")
        tables.append(pq.read_table(path))
    return pa.concat_tables(tables)


def to_numpy(table: pa.Table, column: str) -> np.ndarray:
    """A column as a numpy array shaped (rows, ...) — zero-copy for numeric columns.

    Fixed-size lists are unwrapped to their flat buffer and reshaped; a column of several
    chunks is combined first (one copy).
    """
    col = table.column(column).combine_chunks()
    shape = [len(col)]
    typ = col.type
    while pa.types.is_fixed_size_list(typ):
        shape.append(typ.list_size)
        col = col.flatten()
        typ = typ.value_type
    if pa.types.is_boolean(typ) or pa.types.is_string(typ):
        return np.asarray(col.to_numpy(zero_copy_only=False)).reshape(shape)
    return col.to_numpy(zero_copy_only=True).reshape(shape)
