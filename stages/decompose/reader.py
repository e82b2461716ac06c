"""The decompose artifact as other stages read it: object directories and held-out ids.

The object split (``decompose.split``, :class:`SplitSection`) is part of the decompose
config: downstream stages read it as ``upstream["decompose"].config.split``.

A decompose shard holds ``objects/<id>/`` (``object.xml``, hulls, ``props.json``) and the index
``objects.json`` (object id -> its properties, ``base_id`` for a scaled variant). This module is
the decompose stage's public reader: other stages import nothing else of ``stages.decompose``.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

from stages.decompose.split import TEST_OBJECTS, SplitSection

__all__ = [
    "INDEX_FILE",
    "OBJECTS_DIR",
    "TEST_OBJECTS",
    "SplitSection",
    "base_ids",
    "held_out_ids",
    "object_dirs",
]

OBJECTS_DIR = "objects"
INDEX_FILE = "objects.json"


def object_dirs(shard_dirs: Sequence[Path]) -> dict[str, Path]:
    """Object id -> its directory, across an upstream decompose artifact's shards."""
    out: dict[str, Path] = {}
    for d in shard_dirs:
        index = json.loads((d / INDEX_FILE).read_text())
        for object_id in sorted(index):
            out[object_id] = d / OBJECTS_DIR / object_id
    return out


def base_ids(shard_dirs: Sequence[Path]) -> dict[str, str]:
    """Object id -> the id of the object it is a scaled copy of (itself for a base object),
    across an upstream decompose artifact's shards, in index order."""
    out: dict[str, str] = {}
    for d in shard_dirs:
        index = json.loads((d / INDEX_FILE).read_text())
        for object_id in sorted(index):
            out[object_id] = str(index[object_id].get("base_id", object_id))
    return out


def held_out_ids(heldout: Sequence[str], shard_dirs: Sequence[Path]) -> tuple[str, ...]:
    """The held-out objects and every scaled variant of one (``decompose.scales``): what no
    model may train on. ``heldout`` first, then the variants in index order."""
    base = set(heldout)
    out = list(heldout)
    for object_id, base_id in base_ids(shard_dirs).items():
        if base_id in base and object_id not in out:
            out.append(object_id)
    return tuple(out)
