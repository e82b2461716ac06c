"""What the held_states and release stages read: grasp configurations and held states.

- :func:`read_grasp_configs` reads the hold- or grasp-mode rows of a contacts artifact (columns
  ``config_id, object_id, mode, hand_q, object_pose, in_contact``) with the contacts stage's
  reader.
- :func:`load_held_states` gathers one skill's held states across the shards of a held_states
  artifact.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np

from stages.contacts.reader import ContactsTableError, read_contacts, to_numpy
from stages.held.states import (
    ARRAY_FIELDS,
    HeldStateLibrary,
    LibraryError,
    load_library,
)

__all__ = [
    "LIBRARY_DIR",
    "GraspConfigs",
    "load_held_states",
    "read_grasp_configs",
]

LIBRARY_DIR = "held_states"
"""Folder of a held_states shard that holds one ``<skill>.npz`` per skill."""


class GraspConfigs(NamedTuple):
    """Grasp-mode configurations of one object (rows in config_id order).

    Attributes:
        config_id: configuration ids.  # (N,)
        hand_q: wrist (6) + finger joint targets, action order.  # (N, n_action)
        object_pose: object pose (x, y, z, qw, qx, qy, qz).  # (N, 7)
        in_contact: per-finger contact flags.  # (N, 5)
    """

    config_id: np.ndarray
    hand_q: np.ndarray
    object_pose: np.ndarray
    in_contact: np.ndarray


def read_grasp_configs(shard_dirs: Sequence[Path], mode: str = "hold") -> dict[str, GraspConfigs]:
    """Configurations of one grasp mode (``hold`` or ``grasp``) per object id from a contacts
    artifact's shards.

    Uses the contacts stage's reader (:func:`stages.contacts.reader.read_contacts`).

    Raises:
        LibraryError: a shard is missing its table or meta, or has another schema version.
    """
    try:
        table = read_contacts([Path(d) for d in shard_dirs])
    except ContactsTableError as exc:
        raise LibraryError(str(exc)) from None
    modes = np.asarray(table.column("mode").to_pylist())
    keep = np.flatnonzero(modes == mode)
    if keep.size == 0:
        return {}
    objects = np.asarray(table.column("object_id").to_pylist())[keep]
    ids = to_numpy(table, "config_id")[keep]
    hand_q = to_numpy(table, "hand_q")[keep]
    pose = to_numpy(table, "object_pose")[keep]
    contact = to_numpy(table, "in_contact")[keep]
    out = {}
    for object_id in np.unique(objects):
        sel = np.flatnonzero(objects == object_id)
        sel = sel[np.argsort(ids[sel], kind="stable")]
        out[str(object_id)] = GraspConfigs(
            ids[sel],
            hand_q[sel].astype(np.float64),
            pose[sel].astype(np.float64),
            contact[sel].astype(bool),
        )
    return out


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
    arrays = {name: np.concatenate([getattr(lib, name) for lib in libs]) for name in ARRAY_FIELDS}
    return HeldStateLibrary(
        first.skill, first.object_id, first.fingerprint, **arrays, parts=first.parts
    )
