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
from typing import NamedTuple

import mujoco
import numpy as np

from stages.held_states.simulate import FingerMap, finger_forces, object_pose
from stages.held_states.states import restore_state
from stages.release.config import TrialParams
from stages.sim.scene import Scene

__all__ = [
    "FREE_RANGE_SAMPLES",
    "MaskStats",
    "TrialOutcome",
    "free_range",
    "mask_statistics",
    "run_trial",
]

FREE_RANGE_SAMPLES = 9
"""Values per released joint at which :func:`free_range` checks for contact."""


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


def run_trial(
    scene: Scene,
    fmap: FingerMap,
    data: mujoco.MjData,
    state: np.ndarray,
    reference: np.ndarray,
    fingerprint: str,
    mask: np.ndarray,
    params: TrialParams,
    rng: np.random.Generator,
    on_step: Callable[[mujoco.MjData], None] | None = None,
    model_print: str | None = None,
) -> TrialOutcome:
    """Run one release trial from a held state.

    Args:
        scene: the scene the state belongs to.
        fmap: its finger map.
        data: scratch data (overwritten).
        state: held state vector.  # (n_state,)
        reference: the held reference action.  # (n_action,)
        fingerprint: the state's model fingerprint (checked).
        mask: finger mask, True = preserved.  # (F,)
        params: trial parameters.
        rng: the trial's random generator (pushes).
        on_step: called with ``data`` after every simulation step (e.g. an MCAP recorder);
            it must not change ``data``.
        model_print: ``scene.model``'s fingerprint if known (skips hashing the model).
    """
    model, hand = scene.model, scene.hand
    mask = np.asarray(mask, dtype=bool)
    restore_state(model, data, state, fingerprint, model_print)
    held = object_pose(scene, data)
    released = ~hand.finger_mask_to_action_mask(mask, wrist=False)
    released[:6] = False
    open_action = scene.pose_ctrl(scratch_data(model), hand.pose_vector("open"), reference[:6])
    goal = np.where(released, open_action, reference)
    dt = model.opt.timestep
    steps = max(1, int(round(params.horizon_seconds / dt)))
    every = max(1, int(round(params.disturbance_interval / dt)))
    body = scene.object_body_id
    weight = float(model.body_subtreemass[body]) * float(np.linalg.norm(model.opt.gravity))
    window = max(1, int(round(params.clean_window * steps)))
    # everything the loop applies, computed up front: the pushes (drawn in the order the
    # steps need them) and the ctrl of every step (smoothstep from reference to goal)
    pushes = []
    for _ in range(0, steps, every):
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        pushes.append(params.disturbance_scale * weight * rng.uniform() * direction)
    s = np.arange(1, steps + 1) / steps
    s = s * s * (3.0 - 2.0 * s)
    ctrl = np.repeat(data.ctrl[None], steps, axis=0)
    ctrl[:, scene.actuator_ids] = reference + s[:, None] * (goal - reference)
    peak = np.zeros(len(hand.fingers))  # released fingers' peak force late in the horizon
    late = steps - window
    for k in range(steps):
        if k % every == 0:
            data.xfrc_applied[body, :3] = pushes[k // every]
        data.ctrl[:] = ctrl[k]
        mujoco.mj_step(model, data)
        if on_step is not None:
            on_step(data)
        if k >= late:
            np.maximum(peak, finger_forces(scene, data, fmap), out=peak)
    data.xfrc_applied[body] = 0.0
    for _ in range(int(round(params.settle_seconds / dt))):
        mujoco.mj_step(model, data)
        if on_step is not None:
            on_step(data)
        np.maximum(peak, finger_forces(scene, data, fmap), out=peak)
    end = object_pose(scene, data)
    displacement = float(np.linalg.norm(end[:3] - held[:3]))
    forces = finger_forces(scene, data, fmap)
    # clean: no released finger pushes on the object late in the horizon or while settling,
    # and none still touches it at the end (any contact, however light)
    touching = fmap_touching(scene, data, fmap)
    free = bool(np.all(peak[~mask] < params.clean_force) and not np.any(touching[~mask]))
    released_fingers = [f.name for f, m in zip(hand.fingers, mask, strict=True) if not m]
    joints = np.concatenate(
        [hand.finger_joint_indices(name) for name in released_fingers] or [[]]
    ).astype(int)
    if joints.size:
        q_end = data.qpos[scene.finger_qpos_adr[joints]]
        q_open = hand.pose_vector("open")[joints]
        q_ref = reference[6:][joints]
        span = np.abs(q_ref - q_open).sum()
        frac = 1.0 - np.abs(q_end - q_open).sum() / span if span > 1e-9 else 1.0
        open_fraction = float(np.clip(frac, 0.0, 1.0))
    else:
        open_fraction = float("nan")
    retained = bool(displacement < params.retain_translation and np.all(np.isfinite(end)))
    clean = free and bool(displacement < params.clean_displacement) and retained
    free_frac = free_range(scene, fmap, data, joints) if joints.size else float("nan")
    return TrialOutcome(retained, clean, displacement, forces, open_fraction, free_frac)


_SCRATCH: dict[int, tuple[mujoco.MjModel, mujoco.MjData]] = {}


def scratch_data(model: mujoco.MjModel) -> mujoco.MjData:
    """A scratch ``MjData`` of ``model``, made once per model and process (kinematics sweeps
    and pose targets overwrite the qpos they use, so its earlier contents do not matter)."""
    hit = _SCRATCH.get(id(model))
    if hit is None or hit[0] is not model:
        if len(_SCRATCH) >= 16:
            _SCRATCH.clear()
        hit = _SCRATCH[id(model)] = (model, mujoco.MjData(model))
    return hit[1]


def free_range(scene: Scene, fmap: FingerMap, data: mujoco.MjData, joints: np.ndarray) -> float:
    """Mean fraction of each joint's range over which its finger clears object and table.

    Args:
        scene: the scene.
        fmap: its finger map.
        data: the state to sweep from (not changed; a copy is swept).
        joints: finger-joint indices (spec.finger_joints order) to sweep.  # (K,)

    Returns:
        The mean over ``joints`` of the free share of ``FREE_RANGE_SAMPLES`` values spread
        evenly over the joint's range [0, 1].
    """
    model = scene.model
    scratch = scratch_data(model)
    scratch.qpos[:] = data.qpos
    adr = scene.finger_qpos_adr
    jids = [int(np.flatnonzero(model.jnt_qposadr == adr[j])[0]) for j in joints]
    owner = {
        int(j): i
        for i, f in enumerate(scene.hand.fingers)
        for j in scene.hand.finger_joint_indices(f.name)
    }
    outside = fmap.object_geom.copy()
    outside[scene.table_geom_id] = True
    fracs = []
    for j, jid in zip(joints, jids, strict=True):
        finger = owner[int(j)]
        lo, hi = model.jnt_range[jid]
        free = 0
        for value in np.linspace(lo, hi, FREE_RANGE_SAMPLES):
            scratch.qpos[adr[j]] = value
            mujoco.mj_kinematics(model, scratch)
            mujoco.mj_collision(model, scratch)
            free += not _finger_blocked(scratch, fmap, outside, finger)
        scratch.qpos[adr[j]] = data.qpos[adr[j]]
        fracs.append(free / FREE_RANGE_SAMPLES)
    return float(np.mean(fracs))


def _finger_blocked(data: mujoco.MjData, fmap: FingerMap, outside: np.ndarray, finger: int) -> bool:
    """Whether one finger penetrates a geom of ``outside`` (the object's and the table)."""
    ncon = int(data.ncon)
    if ncon == 0:
        return False
    con = data.contact
    g1, g2 = con.geom1[:ncon], con.geom2[:ncon]
    f1, f2 = fmap.geom_finger[g1], fmap.geom_finger[g2]
    hit = ((f1 == finger) & outside[g2]) | ((f2 == finger) & outside[g1])
    return bool(np.any(hit & (con.dist[:ncon] < 0)))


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
