"""One release trial and the per-mask statistics over many.

A trial restores a held state (exactly, fingerprint-checked), then for ``horizon_seconds`` the
preserved fingers keep the reference grasp targets while the released fingers' targets move
smoothly from the reference to the hand's open pose; a random push on the object (a new
direction and size every ``disturbance_interval``, up to ``disturbance_scale`` times its weight)
acts throughout. After ``settle_seconds`` without pushes the trial is judged:

- **retained**: the object is within ``retain_translation`` of its held position;
- **clean release**: during the last ``clean_window`` of the horizon and the settle time every
  released finger's normal force on the object stays below ``clean_force``, and at the end no
  released finger touches the object at all, and the object stayed within
  ``clean_displacement`` of its held position (the release did not jostle or drop it);
- **open fraction**: how far the released joints got toward the open pose (1 = all the way;
  a finger blocked by the object stays lower).
- **free range** (residual dexterity): at the end of the trial, each released joint is swept
  over its whole range (``FREE_RANGE_SAMPLES`` evenly spaced values, one joint at a time, the
  rest of the hand as it ended) in kinematics; the fraction of the values at which that
  finger does not penetrate the object or the table is the joint's free range, and the mean
  over the released joints is the trial's. 1 = Task B can drive every released joint over
  its full range; a joint pinned against the object gets the share of its range on the free
  side only. (Fingers touching each other do not count: the neighbour may move too.)
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import mujoco
import numpy as np

from stages.held.fingers import FingerMap, finger_forces, object_pose
from stages.held.states import restore_state
from stages.release.config import TrialParams
from stages.release.stepping import PushCheck, run_fast, run_stepwise, schedule
from stages.release.sweep import FREE_RANGE_SAMPLES, free_range, scratch_data
from stages.sim.scene import Scene

__all__ = [
    "FREE_RANGE_SAMPLES",
    "HeldStart",
    "MaskStats",
    "TrialOutcome",
    "TrialScene",
    "free_range",
    "mask_statistics",
    "run_trial",
]


class TrialOutcome(NamedTuple):
    """Result of one release trial.

    Attributes:
        retained: the object is still held.
        clean: the released fingers came free and the object stayed put.
        displacement: object distance from its held position [m].
        finger_force: final normal force per finger [N].  # (F,)
        open_fraction: released joints' progress toward the open pose (nan: none released).
        free_range: mean share of the released joints' ranges clear of object and table at the end
            (:func:`free_range`; nan: none released).
    """

    retained: bool
    clean: bool
    displacement: float
    finger_force: np.ndarray
    open_fraction: float
    free_range: float = float("nan")


@dataclass(frozen=True)
class HeldStart:
    """The held state a trial starts from.

    Attributes:
        state: held state vector.  # (n_state,)
        reference: the held reference action.  # (n_action,)
        fingerprint: the state's model fingerprint (checked on restore).
    """

    state: np.ndarray
    reference: np.ndarray
    fingerprint: str


@dataclass(frozen=True)
class TrialScene:
    """The scene a trial runs in.

    Attributes:
        scene: the scene the held states belong to.
        fmap: its finger map.
        model_print: ``scene.model``'s fingerprint if known (skips hashing the model).
    """

    scene: Scene
    fmap: FingerMap
    model_print: str | None = None


def run_trial(
    world: TrialScene,
    data: mujoco.MjData,
    start: HeldStart,
    mask: np.ndarray,
    params: TrialParams,
    rng: np.random.Generator,
    on_step: Callable[[mujoco.MjData], None] | None = None,
) -> TrialOutcome:
    """Run one release trial from a held state.

    Args:
        world: the scene, its finger map and (if known) its model fingerprint.
        data: scratch data (overwritten).
        start: the held state, its reference action and model fingerprint.
        mask: finger mask, True = preserved.  # (F,)
        params: trial parameters.
        rng: the trial's random generator (pushes).
        on_step: called with ``data`` after every simulation step (e.g. an MCAP recorder);
            it must not change ``data``.
    """
    scene, fmap = world.scene, world.fmap
    model, hand, reference = scene.model, scene.hand, start.reference
    mask = np.asarray(mask, dtype=bool)
    restore_state(model, data, start.state, start.fingerprint, world.model_print)
    held = object_pose(scene, data)
    released = ~hand.finger_mask_to_action_mask(mask, wrist=False)
    released[:6] = False
    open_action = scene.pose_ctrl(scratch_data(model), hand.pose_vector("open"), reference[:6])
    goal = np.where(released, open_action, reference)
    plan = schedule(scene, data, reference, goal, params, rng)
    # clean release needs every released finger's normal force on the object below clean_force
    # at every step late in the horizon and while settling; once one reaches it the answer is
    # known and the remaining steps are not checked (no finger released: nothing to check)
    check = PushCheck(scene, fmap, ~mask, params.clean_force)
    body = scene.object_body_id
    if on_step is None:
        run_fast(model, data, plan, body, check)
    else:
        run_stepwise(model, data, plan, body, check, on_step)
    end = object_pose(scene, data)
    displacement = float(np.linalg.norm(end[:3] - held[:3]))
    forces = finger_forces(scene, data, fmap)
    # clean: no released finger pushes on the object late in the horizon or while settling,
    # and none still touches it at the end (any contact, however light)
    touching = fmap_touching(scene, data, fmap)
    free = bool(not check.pushed and not np.any(touching[~mask]))
    joints, open_fraction = _opening(scene, data, reference, mask)
    retained = bool(displacement < params.retain_translation and np.all(np.isfinite(end)))
    clean = free and bool(displacement < params.clean_displacement) and retained
    free_frac = free_range(scene, fmap, data, joints) if joints.size else float("nan")
    return TrialOutcome(retained, clean, displacement, forces, open_fraction, free_frac)


def _opening(
    scene: Scene, data: mujoco.MjData, reference: np.ndarray, mask: np.ndarray
) -> tuple[np.ndarray, float]:
    """The released finger joints and how far they got toward the open pose (nan: none)."""
    hand = scene.hand
    released_fingers = [f.name for f, m in zip(hand.fingers, mask, strict=True) if not m]
    joints = np.concatenate(
        [hand.finger_joint_indices(name) for name in released_fingers] or [[]]
    ).astype(int)
    if not joints.size:
        return joints, float("nan")
    q_end = data.qpos[scene.finger_qpos_adr[joints]]
    q_open = hand.pose_vector("open")[joints]
    q_ref = reference[6:][joints]
    span = np.abs(q_ref - q_open).sum()
    frac = 1.0 - np.abs(q_end - q_open).sum() / span if span > 1e-9 else 1.0
    return joints, float(np.clip(frac, 0.0, 1.0))


def fmap_touching(scene: Scene, data: mujoco.MjData, fmap: FingerMap) -> np.ndarray:
    """Which fingers have any contact with the object (distance <= 0).  # (F,) bool"""
    out = np.zeros(fmap.n_fingers, dtype=bool)
    for i in range(data.ncon):
        c = data.contact[i]
        if c.dist > 0:
            continue
        for a, b in ((c.geom1, c.geom2), (c.geom2, c.geom1)):
            if fmap.object_geom[a] and fmap.geom_finger[b] >= 0:
                out[fmap.geom_finger[b]] = True
    return out


class MaskStats(NamedTuple):
    """Release statistics of one (skill, mask).

    Attributes:
        skill: Task-A skill.
        mask: finger mask digits (1 = preserved).
        trials: number of trials.
        retention: fraction of trials that kept the object.
        clean_release: fraction of trials whose released fingers let go.
        released_fingers: fingers released to Task B.
        released_joints: finger joints released to Task B.
        open_fraction: mean progress of the released joints toward open (nan: none released).
        residual_dexterity: mean free range of the released joints at the end of the trials
            (:func:`free_range`: share of their ranges not blocked by the object or the
            table; nan: none released).
    """

    skill: str
    mask: str
    trials: int
    retention: float
    clean_release: float
    released_fingers: int
    released_joints: int
    open_fraction: float
    residual_dexterity: float = float("nan")


def mask_statistics(rows: list[dict], joints_per_finger: tuple[int, ...]) -> list[MaskStats]:
    """Aggregate per-trial rows (keys skill, mask, retained, clean, open_fraction) per mask.

    Returns:
        One :class:`MaskStats` per (skill, mask) present, sorted by skill then mask.
    """
    groups: dict[tuple[str, str], list[dict]] = {}
    for r in rows:
        groups.setdefault((r["skill"], r["mask"]), []).append(r)
    out = []
    for (skill, mask), rs in sorted(groups.items()):
        released = [i for i, c in enumerate(mask) if c == "0"]
        fracs = [r["open_fraction"] for r in rs if np.isfinite(r["open_fraction"])]
        free = [r["free_range"] for r in rs if np.isfinite(r.get("free_range", float("nan")))]
        out.append(
            MaskStats(
                skill,
                mask,
                len(rs),
                float(np.mean([r["retained"] for r in rs])),
                float(np.mean([r["clean"] for r in rs])),
                len(released),
                int(sum(joints_per_finger[i] for i in released)),
                float(np.mean(fracs)) if fracs else float("nan"),
                float(np.mean(free)) if free else float("nan"),
            )
        )
    return out
