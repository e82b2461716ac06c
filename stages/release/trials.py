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
from itertools import chain
from typing import NamedTuple

import mujoco
import numpy as np
from mujoco import rollout

from stages.held.fingers import FingerMap, finger_forces, object_pose
from stages.held.states import restore_state
from stages.release.config import TrialParams
from stages.release.sweep import FREE_RANGE_SAMPLES, free_range, scratch_data
from stages.sim.scene import Scene

__all__ = [
    "FREE_RANGE_SAMPLES",
    "MaskStats",
    "TrialOutcome",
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
    # one (steps, nu + nbody * 6) array of every step's ctrl and applied forces: the layout
    # mujoco.rollout reads (mjSTATE_CTRL then mjSTATE_XFRC_APPLIED), ctrl and xfrc views of it
    nu = int(model.nu)
    inputs = np.empty((steps, nu + data.xfrc_applied.size))
    ctrl = inputs[:, :nu]
    xfrc = inputs[:, nu:].reshape(steps, *data.xfrc_applied.shape)
    ctrl[:] = data.ctrl
    ctrl[:, scene.actuator_ids] = reference + s[:, None] * (goal - reference)
    # clean release needs every released finger's normal force on the object below clean_force
    # at every step late in the horizon and while settling; once one reaches it the answer is
    # known and the remaining steps are not checked (no finger released: nothing to check)
    check = _PushCheck(scene, fmap, ~mask, params.clean_force)
    late = steps - window
    xfrc[:] = data.xfrc_applied
    xfrc[:, body, :3] = np.repeat(np.array(pushes), every, axis=0)[:steps]
    ctrl_now, xfrc_now = data.ctrl, data.xfrc_applied  # views into data
    settle = int(round(params.settle_seconds / dt))
    if on_step is None:
        _run_fast(model, data, inputs, pushes, every, body, late, settle, check)
    else:
        for k in range(steps):
            if k % every == 0:
                xfrc_now[body, :3] = pushes[k // every]
            ctrl_now[:] = ctrl[k]
            mujoco.mj_step(model, data)
            on_step(data)
            if k >= late and check.open:
                check(data)
        data.xfrc_applied[body] = 0.0
        for _ in range(settle):
            mujoco.mj_step(model, data)
            on_step(data)
            if check.open:
                check(data)
    end = object_pose(scene, data)
    displacement = float(np.linalg.norm(end[:3] - held[:3]))
    forces = finger_forces(scene, data, fmap)
    # clean: no released finger pushes on the object late in the horizon or while settling,
    # and none still touches it at the end (any contact, however light)
    touching = fmap_touching(scene, data, fmap)
    free = bool(not check.pushed and not np.any(touching[~mask]))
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


def _run_fast(model, data, inputs, pushes, every, body, late, settle, check) -> None:
    """The horizon and the settle time of :func:`run_trial` without ``on_step``: the same
    ``mj_step`` calls with the same inputs, in C (``mujoco.rollout``) wherever the push check
    has nothing to look at (before the late window, and once the check is closed)."""
    steps, nu = len(inputs), int(model.nu)
    ctrl = inputs[:, :nu]
    k = 0
    if check.open and late > 0:
        _step_inputs(model, data, inputs[:late])
        k = late
    ctrl_now, xfrc_now, step = data.ctrl, data.xfrc_applied, mujoco.mj_step
    while k < steps and check.open:  # the late window: the check looks at every step
        if k % every == 0:
            xfrc_now[body, :3] = pushes[k // every]
        ctrl_now[:] = ctrl[k]
        step(model, data)
        check(data)
        k += 1
    if k < steps:
        _step_inputs(model, data, inputs[k:])
    xfrc_now[body] = 0.0
    while settle > 0 and check.open:
        step(model, data)
        check(data)
        settle -= 1
    if settle > 0:
        step(model, data, settle)  # the same steps, in C


def _step_inputs(model: mujoco.MjModel, data: mujoco.MjData, inputs: np.ndarray) -> None:
    """Step ``data`` once per row of ``inputs`` (n, nu + nbody * 6), each step with its row
    as ``data.ctrl`` then ``data.xfrc_applied`` (flattened), in C (``mujoco.rollout``: the same
    ``mj_step`` calls a Python loop makes, bit for bit); ``data`` ends in the last step's state.
    """
    full = mujoco.mjtState.mjSTATE_FULLPHYSICS
    x0 = np.empty(mujoco.mj_stateSize(model, full))
    mujoco.mj_getState(model, data, x0, full)
    rollout.rollout(
        model,
        data,
        x0[None],
        inputs[None],
        control_spec=_INPUTS,
        initial_warmstart=data.qacc_warmstart[None].copy(),
    )


_INPUTS = int(mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_XFRC_APPLIED)


class _PushCheck:
    """Whether a released finger pushed on the object: at some checked step its total normal
    force on the object (summed over its contacts in contact order, as
    :func:`stages.held.fingers.finger_forces` sums it) was not below ``threshold``.

    ``open`` is False once the answer is known (a push seen, or no finger released).
    """

    def __init__(self, scene: Scene, fmap: FingerMap, released: np.ndarray, threshold: float):
        self.model = scene.model
        fingers = set(np.flatnonzero(released).tolist())
        self.threshold = threshold
        # a released finger off the object has force 0, which must be below the threshold too
        self.pushed = bool(fingers) and not 0.0 < threshold
        self.open = bool(fingers) and not self.pushed
        self.wrench = np.zeros(6)
        # (geom, geom) pair (coded a * ngeom + b, either order) of the object and a released
        # finger -> that finger (plain Python: per step this beats small-array numpy calls)
        self.ngeom = ng = int(self.model.ngeom)
        finger_of = fmap.geom_finger.tolist()
        self.pair_finger = {}
        for o in np.flatnonzero(fmap.object_geom).tolist():
            for g, f in enumerate(finger_of):
                if f in fingers:
                    self.pair_finger[o * ng + g] = f
                    self.pair_finger[g * ng + o] = f
        # the released fingers' geoms: a step whose contacts name none of them has no pair
        self.released_geoms = frozenset(g for g, f in enumerate(finger_of) if f in fingers)

    def __call__(self, data: mujoco.MjData) -> None:
        if data.ncon == 0:
            return
        con = data.contact
        pairs = con.geom.tolist()
        if self.released_geoms.isdisjoint(chain.from_iterable(pairs)):
            return
        pair_finger, ng = self.pair_finger, self.ngeom
        sums: dict[int, float] = {}
        adr = None
        for i, (a, b) in enumerate(pairs):
            f = pair_finger.get(a * ng + b)
            if f is None:
                continue
            if adr is None:
                adr = con.efc_address.tolist()
            if adr[i] < 0:
                continue
            mujoco.mj_contactForce(self.model, data, i, self.wrench)
            sums[f] = sums.get(f, 0.0) + self.wrench[0]
        if any(not v < self.threshold for v in sums.values()):
            self.pushed, self.open = True, False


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
