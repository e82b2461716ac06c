"""What the held_states and release stages read: grasp configurations, scenes, held states.

- :func:`read_grasp_configs` reads the grasp-mode rows of a contacts artifact (Parquet columns
  ``config_id, object_id, mode, hand_q, object_pose, in_contact, contact_point_obj,
  contact_normal_obj``).
- :func:`skill_scene` builds (and caches per process) the scene of one object exactly as the
  contacts stage built it, so grasps and held states belong to the same model.
- :func:`load_held_states` gathers one skill's held states across the shards of a held_states
  artifact.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np

from stages.held_states.states import HeldStateLibrary, LibraryError, load_library
from stages.sim.scene import Scene

__all__ = [
    "CONTACTS_FILE",
    "LIBRARY_DIR",
    "GraspConfigs",
    "load_held_states",
    "read_grasp_configs",
    "skill_scene",
]

CONTACTS_FILE = "contacts.parquet"
"""File name of a contacts shard's table."""

LIBRARY_DIR = "held_states"
"""Folder of a held_states shard that holds one ``<skill>.npz`` per skill."""


class GraspConfigs(NamedTuple):
    """Grasp-mode configurations of one object (rows in config_id order).

    Attributes:
        config_id: configuration ids.  # (N,)
        hand_q: wrist (6) + finger actuator targets, action order.  # (N, n_action)
        object_pose: object pose (x, y, z, qw, qx, qy, qz).  # (N, 7)
        in_contact: per-finger contact flags.  # (N, 5)
    """

    config_id: np.ndarray
    hand_q: np.ndarray
    object_pose: np.ndarray
    in_contact: np.ndarray


def _column(table, name: str, rows: int) -> np.ndarray:
    """A (nested) list column as a (rows, k) float array."""
    return np.asarray(table.column(name).to_pylist(), dtype=np.float64).reshape(rows, -1)


def read_grasp_configs(shard_dirs: Sequence[Path]) -> dict[str, GraspConfigs]:
    """Grasp-mode configurations per object id from a contacts artifact's shards.

    Raises:
        LibraryError: a shard has no contacts table or the table lacks a column.
    """
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    need = ("config_id", "object_id", "mode", "hand_q", "object_pose", "in_contact")
    parts: dict[str, list] = {}
    for d in shard_dirs:
        path = Path(d) / CONTACTS_FILE
        if not path.is_file():
            raise LibraryError(f"contacts shard {str(d)!r} has no {CONTACTS_FILE}")
        table = pq.read_table(path)
        missing = [c for c in need if c not in table.column_names]
        if missing:
            raise LibraryError(
                f"{str(path)!r} lacks column(s) {missing}; it has {table.column_names}"
            )
        table = table.filter(pc.equal(table.column("mode"), "grasp"))
        n = table.num_rows
        if n == 0:
            continue
        objects = np.asarray(table.column("object_id").to_pylist())
        cols = {c: _column(table, c, n) for c in ("hand_q", "object_pose", "in_contact")}
        ids = np.asarray(table.column("config_id").to_numpy(zero_copy_only=False))
        for object_id in np.unique(objects):
            sel = objects == object_id
            parts.setdefault(str(object_id), []).append(
                (ids[sel], cols["hand_q"][sel], cols["object_pose"][sel], cols["in_contact"][sel])
            )
    out = {}
    for object_id, chunks in parts.items():
        ids, hand_q, pose, contact = (np.concatenate(x) for x in zip(*chunks, strict=True))
        order = np.argsort(ids, kind="stable")
        out[object_id] = GraspConfigs(
            ids[order],
            hand_q[order].astype(np.float64),
            pose[order].astype(np.float64),
            contact[order].astype(bool),
        )
    return out


@functools.lru_cache(maxsize=16)
def skill_scene(scene_cfg, object_xml: str) -> Scene:
    """The contacts stage's scene for one object (cached per process).

    Args:
        scene_cfg: a :class:`stages.contacts.config.SceneConfig` (hashable, frozen).
        object_xml: the object's object.xml.
    """
    from stages.contacts.config import scene_from_config

    return scene_from_config(scene_cfg, Path(object_xml))


def fresh_scene(scene_cfg, object_xml: str) -> Scene:
    """A newly built (uncached) scene; used by the exact-restore and re-check paths."""
    return skill_scene.__wrapped__(scene_cfg, object_xml)


def load_held_states(shard_dirs: Sequence[Path], skill: str) -> HeldStateLibrary:
    """One skill's held states across a held_states artifact's shards (in shard order).

    Raises:
        LibraryError: no shard has the skill, the shards disagree on the model fingerprint,
            or there is no state at all.
    """
    libs = []
    for d in shard_dirs:
        path = Path(d) / LIBRARY_DIR / f"{skill}.npz"
        if path.is_file():
            lib = load_library(path, allow_empty=True)
            if lib.size:
                libs.append(lib)
    if not libs:
        raise LibraryError(
            f"the held_states artifact has no held state for skill {skill!r} (shards: "
            f"{[str(d) for d in shard_dirs]}); run held_states with that skill or check its "
            "rejection reasons"
        )
    prints = {lib.fingerprint for lib in libs}
    if len(prints) != 1:
        raise LibraryError(f"held states of {skill!r} come from different models: {prints}")
    first = libs[0]
    arrays = {
        name: np.concatenate([getattr(lib, name) for lib in libs])
        for name in HeldStateLibrary._fields[3:]
    }
    return HeldStateLibrary(first.skill, first.object_id, first.fingerprint, **arrays)
