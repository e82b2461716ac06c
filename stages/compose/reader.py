"""The compose artifact as other stages read it (the compose stage's public reader).

A compose shard holds trained residuals under ``residuals/<name>/`` (:mod:`stages.compose.stage`,
:mod:`stages.compose.training`). The composite evaluation loads them with::

    load_task_b_residual(shard_dirs, "GraspBall", "OpenDoor")  # masked Task-B residual pi_B^res
    load_fullres(shard_dirs, "GraspBall", "OpenDoor")        # FullRes.: every dimension, no masks
    load_task_b_residual(shard_dirs, "GraspBall", "OpenDoor", nofinger=True)  # −Finger: wrist only

each a :class:`~stages.compose.protocol.ResidualPolicy` (``act(obs) -> u`` in ``[-1, 1]``,
deterministic, batched numpy; ``obs_dim``, ``act_dim``; ``meta`` says what it was trained
for: ``kind``, ``task_a``, ``task_b``, ``stabilizer`` (the stabilizer that ran alongside, if
any), ``env`` (the environment settings it trained under: its bounds, episode lengths)). The
Task-A stabilizers are the stabilize stage's (:mod:`stages.stabilize.reader`; same format and
names, :func:`residual_name`). The −Finger residuals exist when ``compose.kinds`` lists
``task_b_nofinger`` (study, full).
The environment that made the observations and that scales ``u`` is the one the residual
was trained in (:mod:`stages.compose`'s residual environments). :func:`residual_dirs` lists
what an artifact holds, :func:`residual_summary` a residual's final training figures,
:func:`residual_curves` its learning curves. The runtime composition the residuals run in
(:mod:`stages.compose.runtime`, :mod:`stages.compose.vec_env`, the row switches of
:mod:`stages.compose.synthesis`) is re-exported for the composite evaluation stage, which
imports nothing else of ``stages.compose`` (its Task-A-phase reuse runs the runtime's slot
loop, :mod:`stages.compose.slots`, from stored Task-A phases). The stabilize stage trains its
stabilizers with this stage's environments and PPO and stores them in this format: the
residual training (:mod:`stages.compose.training`, :mod:`stages.compose.envs`), the residual
files (:func:`load_residual`) and its configuration (:class:`StabilizeConfig`) are
re-exported for it, which imports nothing else of ``stages.compose``.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from stages.compose.acting import (  # the runtime composition (cenv's), for the composite stage
    CONTACT_FORCE,
    ResidualBounds,
    check_dims,
    compose_actions,
    composite_success,
    concurrent_actions,
    residual_dims,
    stabilize,
    stabilizer_command,
    stabilizer_joints,
    transition_actions,
    window,
)
from stages.compose.config import PER_SKILL, StabilizeConfig
from stages.compose.envs import env_source, make_residual_env
from stages.compose.names import (
    RESIDUALS_DIR,
    SUMMARY_FILE,
    ComposeArtifactError,
    residual_name,
)
from stages.compose.ppo_log import CURVES_FILE, read_curves
from stages.compose.ppo_params import PPOParams
from stages.compose.residual import ResidualCheckpointError, TrainedResidual, load_residual
from stages.compose.runtime import run_composite
from stages.compose.scene import touch_label
from stages.compose.slots import HeldSlots, Slot, rollout_seeds, row_method, step_task_a
from stages.compose.synthesis import Method, get_method
from stages.compose.terms import task_b_obs, task_b_residual_obs
from stages.compose.training import ResidualItem, ResidualStage, train_item
from stages.compose.vec_env import CompositeVecEnv, PairWorld, load_pair

__all__ = [
    "CONTACT_FORCE",
    "PER_SKILL",
    "PPOParams",
    "ResidualItem",
    "ResidualStage",
    "StabilizeConfig",
    "SUMMARY_FILE",
    "env_source",
    "load_residual",
    "make_residual_env",
    "train_item",
    "CompositeVecEnv",
    "HeldSlots",
    "Method",
    "PairWorld",
    "ResidualBounds",
    "Slot",
    "check_dims",
    "compose_actions",
    "concurrent_actions",
    "composite_success",
    "get_method",
    "load_pair",
    "residual_dims",
    "rollout_seeds",
    "row_method",
    "run_composite",
    "stabilize",
    "stabilizer_command",
    "stabilizer_joints",
    "step_task_a",
    "task_b_obs",
    "task_b_residual_obs",
    "touch_label",
    "transition_actions",
    "window",
    "ComposeArtifactError",
    "ResidualCheckpointError",
    "TrainedResidual",
    "load_fullres",
    "load_residual_of",
    "load_task_b_residual",
    "residual_curves",
    "residual_dirs",
    "residual_name",
    "residual_summary",
]


def residual_dirs(shard_dirs: Sequence[Path]) -> dict[str, Path]:
    """Residual name -> its directory, over the shards in shard order."""
    out: dict[str, Path] = {}
    for d in shard_dirs:
        root = Path(d) / RESIDUALS_DIR
        if root.is_dir():
            for p in sorted(root.iterdir()):
                if p.is_dir():
                    out[p.name] = p
    return out


def _dir(shard_dirs: Sequence[Path], name: str) -> Path:
    dirs = residual_dirs(shard_dirs)
    if name not in dirs:
        have = ", ".join(sorted(dirs)) or "none"
        raise ComposeArtifactError(f"the compose artifact has no residual {name!r}; it has: {have}")
    return dirs[name]


def load_residual_of(
    shard_dirs: Sequence[Path], kind: str, task_a: str, task_b: str | None = None
) -> TrainedResidual:
    """The residual of ``kind`` for Task A (and Task B).

    Raises:
        ComposeArtifactError: no such residual in the artifact.
        ResidualCheckpointError: its files are corrupt or do not match.
    """
    return load_residual(_dir(shard_dirs, residual_name(kind, task_a, task_b)))


def load_task_b_residual(
    shard_dirs: Sequence[Path], task_a: str, task_b: str, nofinger: bool = False
) -> TrainedResidual:
    """The masked Task-B residual of the pair (``nofinger``: the −Finger row's, wrist only)."""
    kind = "task_b_nofinger" if nofinger else "task_b"
    return load_residual_of(shard_dirs, kind, task_a, task_b)


def load_fullres(shard_dirs: Sequence[Path], task_a: str, task_b: str) -> TrainedResidual:
    """The FullRes. residual (every action dimension, no masks) of the pair."""
    return load_residual_of(shard_dirs, "fullres", task_a, task_b)


def residual_summary(shard_dirs: Sequence[Path], name: str) -> dict[str, Any]:
    """A residual's training summary (final return and success, steps, iterations)."""
    return json.loads((_dir(shard_dirs, name) / SUMMARY_FILE).read_text())


def residual_curves(shard_dirs: Sequence[Path], name: str) -> list[dict[str, float | None]]:
    """A residual's learning curves (one row per PPO iteration)."""
    return read_curves(_dir(shard_dirs, name) / CURVES_FILE)
