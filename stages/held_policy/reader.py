"""The held_policy artifact as other stages read it (the held_policy stage's public reader).

A held_policy shard has held_states' layout (``held_states/<skill>.npz``, the format of
:mod:`stages.held.states`, and ``attempts.parquet``), so :func:`load_policy_held_states` reads
it with held_states' reader; a state is restored as any held state
(:func:`stages.held.scene.scene_tools`, :func:`stages.held.states.restore_state`). Other stages
import nothing else of ``stages.held_policy``.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from stages.held.states import HeldStateLibrary, LibraryError, load_library
from stages.held_states.reader import LIBRARY_DIR, load_held_states

__all__ = ["LIBRARY_DIR", "load_policy_held_states"]


def load_policy_held_states(shard_dirs: Sequence[Path], skill: str) -> HeldStateLibrary:
    """One skill's policy held states across a held_policy artifact's shards (shard order).

    Raises:
        LibraryError: no shard has a state of the skill (one line naming the remedy), the
            shards disagree on the model fingerprint, or a file is malformed.
    """
    sizes = [
        load_library(p, allow_empty=True).size
        for d in shard_dirs
        if (p := Path(d) / LIBRARY_DIR / f"{skill}.npz").is_file()
    ]
    if not any(sizes):
        raise LibraryError(
            f"the held_policy artifact has no held state for skill {skill!r} (shards: "
            f"{[str(d) for d in shard_dirs]}); run held_policy with that skill or check its "
            "rejection reasons (policy_<reason>: the frozen policy failed; disturbance_<dir>)"
        )
    return load_held_states(shard_dirs, skill)
