"""The stabilize artifact as other stages read it (the stabilize stage's public reader).

A stabilize shard holds trained stabilizers under ``residuals/<name>/``, ``<name>``
``stabilizer__<TaskA>`` or ``stabilizer_nofinger__<TaskA>`` (the −Finger row's, mask 11111),
in the compose stage's residual format (:mod:`stages.compose.training`). The compose stage
runs them alongside its Task-B residuals and the composite evaluation in its rows::

    load_stabilizer(shard_dirs, "GraspBall")                 # Task-A stabilizer pi_A^res
    load_stabilizer(shard_dirs, "GraspBall", nofinger=True)  # −Finger: every finger joint
    stabilizer_dir(shard_dirs, "GraspBall")                  # its directory (load_residual)

each a :class:`~stages.compose.residual.TrainedResidual` (``act(obs) -> u`` in ``[-1, 1]``;
``meta``: ``kind``, ``task_a``, ``finger_mask`` (the preserved fingers it acts on), ``env``
(the ``stabilize.env`` settings it trained under: its bound ``beta``, episodes, transition)).
:func:`stabilizer_summary` gives a stabilizer's final training figures.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from pipeline.errors import InputError
from stages.compose.reader import (
    SUMMARY_FILE,
    TrainedResidual,
    load_residual,
    residual_dirs,
    residual_name,
)

__all__ = [
    "StabilizeArtifactError",
    "load_stabilizer",
    "stabilizer_dir",
    "stabilizer_dirs",
    "stabilizer_summary",
]


class StabilizeArtifactError(InputError):
    """The stabilize artifact lacks a stabilizer (names the ones it has)."""


def stabilizer_dirs(shard_dirs: Sequence[Path]) -> dict[str, Path]:
    """Stabilizer name -> its directory, over the shards in shard order."""
    return residual_dirs(shard_dirs)


def stabilizer_dir(shard_dirs: Sequence[Path], task_a: str, nofinger: bool = False) -> Path:
    """The directory of the stabilizer of ``task_a`` (``nofinger``: the −Finger row's).

    Raises:
        StabilizeArtifactError: the artifact has no such stabilizer (one line, naming it and
            what the artifact has).
    """
    name = residual_name("stabilizer_nofinger" if nofinger else "stabilizer", task_a)
    dirs = stabilizer_dirs(shard_dirs)
    if name not in dirs:
        have = ", ".join(sorted(dirs)) or "none"
        raise StabilizeArtifactError(
            f"the stabilize artifact has no stabilizer {name!r} (stabilize.task_a, "
            f"stabilize.kinds); it has: {have}"
        )
    return dirs[name]


def load_stabilizer(
    shard_dirs: Sequence[Path], task_a: str, nofinger: bool = False
) -> TrainedResidual:
    """The stabilizer of ``task_a`` (``nofinger``: the −Finger row's, mask 11111).

    Raises:
        StabilizeArtifactError: no such stabilizer.
        ResidualCheckpointError: its files are corrupt or do not match.
    """
    return load_residual(stabilizer_dir(shard_dirs, task_a, nofinger))


def stabilizer_summary(
    shard_dirs: Sequence[Path], task_a: str, nofinger: bool = False
) -> dict[str, Any]:
    """A stabilizer's training summary (final return and success, steps, iterations)."""
    return json.loads((stabilizer_dir(shard_dirs, task_a, nofinger) / SUMMARY_FILE).read_text())
