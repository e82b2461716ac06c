"""Grasp execution and the disturbance test, in MuJoCo.

A grasp-mode configuration gives the hand action (wrist + finger targets) of a grasp. The
held-state pipeline of one configuration is:

1. **approach**: the hand starts backed off from the grasp (``approach`` offset of the wrist)
   with the fingers pre-shaped part of the way from the open pose to the grasp, the object
   resting on the table; the wrist moves to the grasp pose.
2. **close and squeeze**: the finger targets move to the grasp and on past it by ``squeeze``
   [rad] (per finger, along the closing direction), so the position actuators press the pads
   into the object.
3. **lift** the wrist by the skill's lift height, then (PourMug) **tilt** it about the world x
   axis into the pouring pose, then **hold** with the final targets (the reference grasp).

The **disturbance test** (:mod:`stages.held.disturbance`, as in DexGraspBench) restores the
held state and pushes the object with an external force along +x, -x, +y, -y, +z, -z in turn
(each from the held state) for a fixed time; the grasp passes when in every direction the
object moves less than ``max_translation`` and turns less than ``max_rotation``.

Gravity acts on the object; the hand is gravity-compensated (the scene's ``hand_gravcomp``).
"""

from __future__ import annotations

from typing import NamedTuple

import mujoco
import numpy as np

from stages.held.disturbance import DIRECTIONS, DisturbanceResult, disturbance_test
from stages.held.fingers import FingerMap, finger_forces, object_pose
from stages.held.skills import Skill
from stages.held_states.config import GraspPhases
from stages.sim.scene import Scene

__all__ = [
    "DIRECTIONS",
    "DisturbanceResult",
    "GraspOutcome",
    "disturbance_test",
    "execute_grasp",
    "squeeze_targets",
    "wrap_targets",
]


def squeeze_targets(
    scene: Scene,
    grasp: np.ndarray,
    preshape: np.ndarray,
    squeeze: float,
    curl: np.ndarray | None = None,
):
    """Finger targets continued past the grasp along each finger's closing direction.

    A finger's closing direction is its way from the pre-shape to the grasp. Joints at their
    control limit cannot go on (a pinching finger whose knuckle is fully flexed would not press
    at all): the part of the squeeze they lose is carried on by the finger's other joints along
    its ``curl``, so every squeezing finger presses.

    Args:
        scene: the scene.
        grasp: the grasp action.  # (n_action,)
        preshape: the pre-shape action the fingers close from.  # (n_action,)
        squeeze: joint-space distance past the grasp, per finger [rad].
        curl: the hand's curl direction in action space (e.g. neutral - open targets); None:
            no redistribution.  # (n_action,)

    Returns:
        (n_action,) action with squeezed finger targets (wrist unchanged), clipped into the
        action ranges (:meth:`Scene.action_range`).
    """
    lo, hi = scene.action_range()
    out = np.array(grasp, dtype=np.float64)
    for finger in scene.hand.fingers:
        idx = scene.hand.finger_action_indices(finger.name)
        step = grasp[idx] - preshape[idx]
        norm = np.linalg.norm(step)
        if norm <= 1e-6:
            continue
        target = np.clip(out[idx] + squeeze * step / norm, lo[idx], hi[idx])
        lost = squeeze - float(np.linalg.norm(target - out[idx]))
        if curl is not None and lost > 1e-6:
            c = np.asarray(curl, dtype=np.float64)[idx]
            room = np.where(c > 0, target < hi[idx] - 1e-9, target > lo[idx] + 1e-9)
            c = np.where(room, c, 0.0)
            if np.linalg.norm(c) > 1e-6:
                target = np.clip(target + lost * c / np.linalg.norm(c), lo[idx], hi[idx])
        out[idx] = target
    return out


def wrap_targets(
    scene: Scene, data: mujoco.MjData, grasp: np.ndarray, free: np.ndarray
) -> np.ndarray:
    """A grasp whose free fingers target the neutral pose (the squeeze then closes them on).

    Args:
        scene: the scene.
        data: scratch data of the scene.
        grasp: the grasp action.  # (n_action,)
        free: fingers to wrap.  # (F,)

    Returns:
        (n_action,) action.
    """
    hand = scene.hand
    neutral = scene.pose_ctrl(data, hand.pose_vector("neutral"), grasp[:6])
    out = np.array(grasp, dtype=np.float64)
    for i in np.flatnonzero(free):
        idx = hand.finger_action_indices(hand.fingers[i].name)
        trial = out.copy()
        trial[idx] = neutral[idx]
        if not _self_collides(scene, data, trial):  # e.g. a cupped little finger on the ring
            out = trial
    return out


def _self_collides(scene: Scene, data: mujoco.MjData, action: np.ndarray) -> bool:
    """Whether two hand geoms penetrate in the pose that realises ``action``."""
    q = _finger_q(scene, data, action)
    mujoco.mj_resetData(scene.model, data)
    data.qpos[scene.finger_qpos_adr] = q
    data.qpos[scene.wrist_qpos_adr] = action[:6]
    mujoco.mj_fwdPosition(scene.model, data)
    body = scene.model.geom_bodyid
    root = scene.model.body_rootid
    hand_root = root[scene.palm_body_id]
    for c in data.contact[: data.ncon]:
        g1, g2 = int(c.geom[0]), int(c.geom[1])
        if c.dist < -1e-4 and root[body[g1]] == hand_root and root[body[g2]] == hand_root:
            return True
    return False


class GraspOutcome(NamedTuple):
    """Result of :func:`execute_grasp`.

    Attributes:
        ok: whether the object ended up held (lifted and still).
        reason: rejection reason ("" when ok).
        reference: the held reference action (final targets).  # (n_action,)
        forces: final normal force per finger [N].  # (F,)
    """

    ok: bool
    reason: str
    reference: np.ndarray
    forces: np.ndarray


def _ramp(scene, data, start, end, seconds, on_step=None):
    steps = max(1, int(round(seconds / scene.model.opt.timestep)))
    for k in range(1, steps + 1):
        s = k / steps
        s = s * s * (3.0 - 2.0 * s)  # smoothstep: zero velocity at both ends
        scene.set_action(data, (1.0 - s) * start + s * end)
        mujoco.mj_step(scene.model, data)
        if on_step is not None:
            on_step(data)


def _hold(scene, data, action, seconds, on_step=None):
    scene.set_action(data, action)
    for _ in range(max(0, int(round(seconds / scene.model.opt.timestep)))):
        mujoco.mj_step(scene.model, data)
        if on_step is not None:
            on_step(data)


def execute_grasp(
    scene: Scene,
    data: mujoco.MjData,
    grasp: np.ndarray,
    skill: Skill,
    phases: GraspPhases,
    fmap: FingerMap,
    start_pose: np.ndarray | None = None,
    free: np.ndarray | None = None,
    on_step=None,
) -> GraspOutcome:
    """Run approach, close and squeeze, lift, tilt and hold from a grasp configuration.

    Args:
        scene: the scene (object resting on the table).
        data: data of the scene; left in the held state on success.
        grasp: grasp action (wrist 6 + finger targets).  # (n_action,)
        skill: the Task-A skill (lift height, tilt).
        phases: timing and shaping of the phases.
        fmap: finger map of the scene.
        start_pose: the object's start pose (x, y, z, qw, qx, qy, qz); resting if None.
        free: fingers the grasp does not place (F,); with ``phases.wrap_free_fingers`` their
            targets become the neutral pose (:func:`wrap_targets`). None: all placed.
        on_step: called with ``data`` after every simulation step (e.g. an MCAP recorder of
            a grasp); it must not change ``data``.

    Returns:
        The outcome; on rejection ``reason`` is one of "start_penetration",
        "too_few_contacts", "lift_failed", "hold_slipped", "unstable".
    """
    hand = scene.hand
    grasp = np.asarray(grasp, dtype=np.float64)
    if free is not None and phases.wrap_free_fingers:
        grasp = wrap_targets(scene, data, grasp, free)
    open_q = scene.pose_ctrl(data, hand.pose_vector("open"))[6:]
    curl = scene.pose_ctrl(data, hand.pose_vector("neutral"))  # (before the reset: scratch)
    curl[6:] -= open_q
    preshape = grasp.copy()
    preshape[6:] = open_q + phases.preshape * (grasp[6:] - open_q)
    start = preshape.copy()
    start[:3] += np.asarray(phases.approach)
    scene.reset(data, q=_finger_q(scene, data, start), wrist=start[:6], object_pose=start_pose)
    if data.ncon and min(data.contact[i].dist for i in range(data.ncon)) < -phases.max_start_depth:
        return GraspOutcome(False, "start_penetration", grasp, np.zeros(fmap.n_fingers))
    _ramp(scene, data, start, preshape, phases.approach_seconds, on_step)
    squeezed = squeeze_targets(scene, grasp, preshape, phases.squeeze, curl)
    _ramp(scene, data, preshape, squeezed, phases.close_seconds, on_step)
    _hold(scene, data, squeezed, phases.settle_seconds, on_step)
    forces = finger_forces(scene, data, fmap)
    if int(np.sum(forces > phases.contact_force)) < phases.min_fingers:
        return GraspOutcome(False, "too_few_contacts", squeezed, forces)
    z0 = object_pose(scene, data)[2]
    lifted = squeezed.copy()
    lifted[2] += skill.lift_height
    _ramp(scene, data, squeezed, lifted, phases.lift_seconds, on_step)
    final = lifted
    if skill.tilt != 0.0:
        final = lifted.copy()
        final[3] += skill.tilt
        _ramp(scene, data, lifted, final, phases.tilt_seconds, on_step)
    before = object_pose(scene, data)
    _hold(scene, data, final, phases.hold_seconds, on_step)
    after = object_pose(scene, data)
    forces = finger_forces(scene, data, fmap)
    if not np.all(np.isfinite(data.qpos)) or data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number:
        return GraspOutcome(False, "unstable", final, forces)
    if after[2] - z0 < phases.min_lift_fraction * skill.lift_height:
        return GraspOutcome(False, "lift_failed", final, forces)
    moved = np.linalg.norm(after[:3] - before[:3])
    if moved > phases.max_hold_drift or np.sum(forces > phases.contact_force) < phases.min_fingers:
        return GraspOutcome(False, "hold_slipped", final, forces)
    return GraspOutcome(True, "", final, forces)


def _finger_q(scene: Scene, data: mujoco.MjData, action: np.ndarray) -> np.ndarray:
    """Finger joint angles that realise a finger action: its joint targets (the action is joint
    space for every hand, tendon-coupled joints included)."""
    return np.array(action[6:], dtype=np.float64)
