"""The residual environments the stabilize and compose stages train in, built from the upstream
artifacts.

:func:`env_source` (in ``plan``, main process) gathers what one residual's environment is made
from into a small picklable :class:`EnvSource` (shard directories, configs, the finger mask
it trains on); :func:`make_residual_env` (in the worker) builds the
:class:`~stages.compose.protocol.ResidualEnv` from it (cenv's environments:
:class:`stages.compose.residual_envs.StabilizerEnv`, the Task-B and FullRes. residual
environments of :mod:`stages.compose.task_b_env`).

A Task-A skill has one stabilizer (the seed: one per Task-A skill, trained in isolation); it
trains on the union of the preserved fingers of the skill's pairs' masks (the release stage
chooses a mask per pair), recorded as ``finger_mask`` in the residual's meta, so a pair whose
mask preserves the same fingers runs it as trained.

The stabilizers are trained by the stabilize stage (:mod:`stages.stabilize`), before this
stage; a Task-B residual (``task_b``, ``task_b_nofinger``) trains with its Task A's trained
stabilizer running alongside, frozen, on the preserved joints (``stabilizer``: the loaded
policy; the paper's training order), or with the Task-A side holding ``q_hold`` (``None``:
``compose.task_b_stabilizer: hold``). A stabilizer acts on the fingers it was trained on
(``finger_mask`` in its meta): a pair whose mask preserves other fingers is refused. FullRes.
never runs one (its definition).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any, NamedTuple

from pipeline.errors import InputError
from stages.compose.acting import ResidualBounds
from stages.compose.config import NO_FINGER_MASK, PER_SKILL, EnvParams
from stages.compose.protocol import ResidualEnv, ResidualPolicy
from stages.compose.residual_envs import StabilizerEnv
from stages.compose.task_b_env import TaskBResidualEnv
from stages.compose.vec_env import PairWorld, load_pair
from stages.decompose.reader import object_dirs
from stages.release.reader import load_pair_mask

__all__ = ["EnvSource", "env_meta", "env_source", "make_residual_env", "union_mask"]


class ComposeInputError(InputError):
    """The upstream artifacts cannot serve a residual."""


class EnvSource(NamedTuple):
    """What one residual's environment is built from (picklable)."""

    task_a: str
    task_b: str
    stabilizer_pairs: tuple[str, ...]  # a stabilizer: the Task Bs whose masks it unites
    scene_cfg: Any
    object_dirs: Mapping[str, Path]
    held_dirs: tuple[Path, ...]
    held_source: str
    release_gathered: Path
    primitives_dirs: tuple[Path, ...]
    env: EnvParams


def union_mask(masks: list[str]) -> str:
    """The fingers any of the masks preserves ('1' where one has a '1')."""
    return "".join("1" if "1" in col else "0" for col in zip(*masks, strict=True))


def stabilizer_mask(src: EnvSource, world: PairWorld) -> str:
    """The fingers a stabilizer preserves: the union over its pairs' masks."""
    hand = world.scene.scene.hand
    return union_mask(
        [
            load_pair_mask(src.release_gathered, src.task_a, b, hand).mask
            for b in src.stabilizer_pairs
        ]
    )


def env_source(
    kind: str,
    task_a: str,
    task_b: str | None,
    task_bs: tuple[str, ...],
    upstream: Mapping,
    env: EnvParams,
) -> EnvSource:
    """The environment inputs of one residual (``task_b`` None: the stabilizer of ``task_a``,
    trained on the union of its pairs' masks over ``task_bs``; it needs no ``primitives``
    view, the frozen Task-B policy being the Task-B residuals' only)."""
    release = upstream["release"]
    held_source = release.config.held_source
    held = upstream["held_policy" if held_source == "policy" else "held_states"]
    if release.gathered is None:
        raise ComposeInputError("the release artifact has no gathered/ (its masks): rerun it")
    return EnvSource(
        task_a,
        task_b or task_bs[0],
        tuple(task_bs) if task_b is None else (),
        upstream["contacts"].config.scene,
        object_dirs(upstream["decompose"].shard_dirs),
        tuple(held.shard_dirs),
        held_source,
        release.gathered,
        tuple(upstream["primitives"].shard_dirs) if "primitives" in upstream else (),
        env,
    )


def env_meta(env: ResidualEnv) -> dict[str, Any]:
    """What an evaluation must know of a training environment besides the settings: the
    fingers a stabilizer preserves."""
    pool = getattr(env, "pool", None)
    return {"finger_mask": pool.finger_mask} if pool is not None else {}


def make_residual_env(
    kind: str, src: EnvSource, num_envs: int, stabilizer: ResidualPolicy | None = None
) -> ResidualEnv:
    """The training environment of residual ``kind`` with ``num_envs`` environments
    (``stabilizer``: the frozen Task-A stabilizer running alongside a Task-B residual; None:
    ``q_hold`` on the preserved joints).

    Raises:
        ComposeInputError: a stabilizer given to a kind that runs none, or one trained on
            other fingers than the pair's mask preserves.
    """
    if stabilizer is not None and kind not in ("task_b", "task_b_nofinger"):
        raise ComposeInputError(f"a {kind} residual trains with no stabilizer alongside")
    world = load_pair(
        src.task_a,
        src.task_b,
        scene_cfg=src.scene_cfg,
        object_dirs=src.object_dirs,
        held_dirs=src.held_dirs,
        held_source=src.held_source,
        release_gathered=src.release_gathered,
        primitives_dirs=None if kind in PER_SKILL else src.primitives_dirs,
    )
    e = src.env
    nofinger = kind.endswith("_nofinger")
    if kind in PER_SKILL:
        return StabilizerEnv(
            world,
            num_envs,
            finger_mask=NO_FINGER_MASK if nofinger else stabilizer_mask(src, world),
            beta=e.beta,
            max_episode_steps=e.stabilizer_episode_steps,
            transition_steps=e.transition_steps,
        )
    if kind in ("task_b", "fullres", "task_b_nofinger"):
        bounds = ResidualBounds(
            e.beta,
            e.beta_wrist_translation,
            e.beta_wrist_rotation,
            e.beta_fingers,
            e.beta_fingers_full,
        )
        mask = NO_FINGER_MASK if nofinger else None
        if stabilizer is not None:
            _check_stabilizer(stabilizer, mask or world.mask.mask, src)
        return TaskBResidualEnv(
            world,
            num_envs,
            full=kind == "fullres",
            stabilizer=stabilizer,  # None: q_hold on the preserved joints (module docstring)
            bounds=bounds,
            max_episode_steps=e.task_b_episode_steps or None,
            transition_steps=e.transition_steps,
            finger_mask=mask,
            task_b_view=e.task_b_view,
        )
    raise ComposeInputError(f"unknown residual kind {kind!r}")


def _check_stabilizer(stabilizer: ResidualPolicy, mask: str, src: EnvSource) -> None:
    trained = (getattr(stabilizer, "meta", None) or {}).get("finger_mask")
    if trained is not None and trained != mask:
        raise ComposeInputError(
            f"the stabilizer of {src.task_a} was trained on finger mask {trained}; the pair "
            f"{src.task_a}/{src.task_b} runs mask {mask}: train the stabilizer on this pair's "
            "mask (stabilize.task_b) or use compose.task_b_stabilizer: hold"
        )
