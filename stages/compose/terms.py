"""Observation, reward and disturbance terms of the composite environments (issue 28).

Every function reads one environment's ``(CompositeScene, MjData)``; the vectorized
environments stack them. Frames: "palm frame" = the palm body's axes and origin.

Object terms (:func:`object_terms`, 13 numbers): the object's position (3) and orientation
(quaternion w, x, y, z with w >= 0; 4) in the palm frame, and its linear (3) and angular (3)
velocity relative to the palm, in the palm frame (``mj_objectVelocity`` of both bodies, world
axes, subtracted, rotated).

Stabilizer observation (:func:`stabilizer_obs`, ``4 P + 53`` numbers for P preserved joints):

===========  ==============================================================================
P            preserved joint positions [rad]
P            preserved joint velocities [rad/s]
13           object terms
F (5)        fingertip (pad site) to object-centre distances [m]
F (5)        binary finger-object contacts (normal force > ``contact_force``)
P            torque features: the actuator force on each preserved joint
             (``qfrc_actuator``) [N m]
P            the previous residual (in [-1, 1])
28           the executed base action (the action written to the actuators before this
             step's residual: Task B's or the disturbance's wrist and released fingers, q_hold)
2            phase (:func:`phase`): in the transition (1/0), seconds since the held state
             over :data:`PHASE_SECONDS`, saturating at 1
===========  ==============================================================================

Task-B observation (:func:`task_b_obs`): :meth:`FixtureEnv.observation`'s layout (wrist 6,
fingers 22, action site relative to the palm 3, fixture joint coordinate and velocity 2), so the
frozen Task-B policy reads the composite scene as its own.

What the frozen Task-B policy reads of the joints it does not own (:class:`TaskBView`,
``compose.env.task_b_view``): in a masked row the preserved fingers hold the object and never
follow Task B's commands. ``measured`` shows them as they are (curled around the object, a hand
the Task-B policy never saw in its demonstrations); ``commanded`` shows them where the Task-B
policy last commanded them, from Task B's start pose (the open hand) on: the policy reads the
hand it believes it drives, as if those joints tracked its targets exactly, while every joint
it does own, the wrist and the fixture stay measured. Rows where Task B writes every dimension
(Frozen, FullRes., −Mask's blend) always read ``measured``.

Task-B residual observation (:func:`task_b_residual_obs`): the Task-B observation (33), the
object terms (13), the object's displacement from its held palm-frame position (3), the binary
contacts (F), the previous residual (its dimension), the frozen Task-B action (28).

Rewards (:class:`RewardWeights`; exact terms, per control step):

- stabilizer: ``r = w_pos exp(-d / s_pos) + w_rot exp(-θ / s_rot) - w_vel |v_rel|
  - w_res mean(u²) - w_smooth mean((u - u_prev)²) - w_drop [dropped]`` with ``d`` the
  object's palm-frame displacement from its held position [m], ``θ`` its rotation from its
  held palm-frame orientation [rad], ``v_rel`` its velocity relative to the palm [m/s].
  Defaults: w_pos 1.0, s_pos 0.01 m, w_rot 0.3, s_rot 0.2 rad, w_vel 0.1, w_res 0.05,
  w_smooth 0.02, w_drop 10. Why: the seed's formula is illegible; its text says "reward for
  keeping the object retained relative to the palm, with a residual-magnitude regularizer".
  The exponentials are bounded, positive "still held" terms (an episode that keeps the object
  earns ~1.3 per step, one that drops it loses the rest of the episode plus ``w_drop``), their
  scales are a tenth of the drop threshold (5 cm) and of a visible twist; the velocity term
  damps slip before it becomes displacement; the residual terms (0.05, 0.02) are small enough
  that a full-scale residual (cost 0.05) is worth a 0.5 mm less displacement, so the policy
  corrects only when it helps, and the smoothness term stops chattering.
- Task-B residual: ``r = w_progress Δprogress + w_success [success] - w_dist Δd̄ - w_res
  mean(u²) - w_drop [dropped]`` with ``Δprogress`` the increase of the fixture's progress
  (:meth:`FixtureSpec.progress_at`, 0..1) this step, ``success`` its goal reached (the
  episode ends) and ``Δd̄`` this step's increase of the object's palm-frame displacement from
  its held position, capped at the drop threshold (``d̄ = min(d, 5 cm)``; the first step's
  is measured from the hand-over). Defaults: w_progress 10, w_success 5, w_dist 10 per m,
  w_res 0.05, w_drop 5. Why: the fixture reward is the Task-B skill's own measure (dense
  progress, a bonus at the goal); 10 per unit progress makes the whole task worth 15; a drop
  costs as much as a third of the task, so the residual cannot buy progress with the grasp.
  The object-to-palm distance penalty is the potential-based form of ``-w_dist d`` (Ng et
  al. 1999, with potential ``-w_dist d̄``): every millimetre of slip costs when it happens
  (10 per m), a millimetre won back earns as much, and over an episode the terms sum to
  ``-w_dist (d̄_end - d̄_start)``, at most the 0.5 of a slip to the threshold. Charged per
  step instead (``-w_dist d`` every step, up to -0.5 at the threshold, as through the
  sixteenth stop), a drop ended the penalty, so once the object had slipped a few
  centimetres, dropping it at once paid more than holding on: the residuals of PickCan +
  OpenMicrowave learned episodes of 8 steps on two training seeds. Charging a drop the rest
  of the episode's penalty instead made the residuals hold on and stop pulling (thirteenth
  stop). docs/experiments.md, "The Task-B reward's distance term", has the measurements.

Disturbances (:class:`Disturbance`, stabilizer training): the wrist target follows a piecewise
linear path through random offsets from the held wrist (a new offset, uniform within
``wrist_translation`` [m] per axis and ``wrist_rotation`` [rad] per axis, every ``interval``
seconds), so the hand translates and turns as a Task-B policy moves it; the released fingers'
targets likewise move between uniform draws over their joint ranges; and a random push on the
object (up to ``push_scale`` times its weight, a new one every ``interval``, as the release
trials push).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from stages.compose.config import TASK_B_VIEWS
from stages.held.fingers import finger_forces, rotation_angle

__all__ = [
    "PHASE_SECONDS",
    "phase",
    "held_displacement",
    "held_offsets",
    "Disturbance",
    "RewardWeights",
    "TaskBWeights",
    "contacts",
    "object_terms",
    "palm_offset",
    "stabilizer_obs",
    "stabilizer_reward",
    "TASK_B_VIEWS",
    "TaskBView",
    "task_b_obs",
    "task_b_residual_obs",
    "task_b_reward",
    "tip_distances",
]


PHASE_SECONDS = 3.0
"""The phase clock saturates after this long since the held state [s]."""


def phase(in_transition: bool, seconds: float) -> tuple[float, float]:
    """The stabilizer's phase indicator: (in the transition 1/0, min(seconds / 3 s, 1))."""
    return float(bool(in_transition)), min(float(seconds) / PHASE_SECONDS, 1.0)


def _palm(cs, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
    p = cs.scene.palm_body_id
    return data.xpos[p], data.xmat[p].reshape(3, 3)


def _palm_position(cs, data: mujoco.MjData) -> np.ndarray:
    """The object's position in the palm frame.  # (3,)"""
    pos, rot = _palm(cs, data)
    return rot.T @ (data.xpos[cs.scene.object_body_id] - pos)


def palm_offset(cs, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
    """The object's position (3) and orientation quaternion (4, w >= 0) in the palm frame."""
    pos, rot = _palm(cs, data)
    body = cs.scene.object_body_id
    rel_pos = rot.T @ (data.xpos[body] - pos)  # as _palm_position (the palm looked up once)
    rel_mat = rot.T @ data.xmat[body].reshape(3, 3)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, rel_mat.reshape(-1))
    return rel_pos, (-quat if quat[0] < 0 else quat)


def object_terms(cs, data: mujoco.MjData) -> np.ndarray:
    """Object pose and velocity relative to the palm, palm frame.  # (13,)"""
    m = cs.model
    rel_pos, quat = palm_offset(cs, data)
    rot = data.xmat[cs.scene.palm_body_id].reshape(3, 3)
    v_obj, v_palm = np.zeros(6), np.zeros(6)
    mujoco.mj_objectVelocity(m, data, mujoco.mjtObj.mjOBJ_BODY, cs.scene.object_body_id, v_obj, 0)
    mujoco.mj_objectVelocity(m, data, mujoco.mjtObj.mjOBJ_BODY, cs.scene.palm_body_id, v_palm, 0)
    rel = v_obj - v_palm  # (angular, linear), world axes
    return np.concatenate([rel_pos, quat, rot.T @ rel[3:], rot.T @ rel[:3]])


def tip_distances(cs, data: mujoco.MjData) -> np.ndarray:
    """Pad site to object centre, per finger [m].  # (F,)"""
    obj = data.xpos[cs.scene.object_body_id]
    return np.linalg.norm(data.site_xpos[cs.scene.pad_site_ids] - obj, axis=1)


def contacts(cs, data: mujoco.MjData, threshold: float) -> np.ndarray:
    """Per finger: its normal force on the object exceeds ``threshold`` [N] (1/0).  # (F,)"""
    return (finger_forces(cs.scene, data, cs.fmap) > threshold).astype(np.float64)


def task_b_obs(cs, data: mujoco.MjData) -> np.ndarray:
    """The frozen Task-B policy's observation (FixtureEnv's layout).  # (33,)"""
    s = cs.scene
    rel = data.site_xpos[cs.fixture_site] - data.xpos[s.palm_body_id]
    return np.concatenate(
        [
            data.qpos[s.wrist_qpos_adr],
            data.qpos[s.finger_qpos_adr],
            rel,
            [data.qpos[cs.fixture_qadr], data.qvel[cs.fixture_dadr]],
        ]
    )


class TaskBView:
    """The frozen Task-B policy's observation per environment, with the preserved fingers as
    ``mode`` says (module docstring).

    Args:
        open_q: Task B's start pose of the 22 finger joints (the open hand).  # (22,)
        hidden: indices into the finger joints of the joints Task B does not own.
        lo, hi: the 28 actuator ranges (a command is shown clipped into them).
        n: environments.
        mode: one of :data:`TASK_B_VIEWS`; ``measured`` (or no hidden joint) changes nothing.
    """

    def __init__(self, open_q, hidden, lo, hi, n: int, mode: str = "measured"):
        if mode not in TASK_B_VIEWS:
            raise ValueError(f"task_b_view {mode!r}; valid: {', '.join(TASK_B_VIEWS)}")
        self.hidden = np.asarray(hidden, dtype=int)
        self.active = mode == "commanded" and self.hidden.size > 0
        self.open_q = np.asarray(open_q, dtype=float)
        self.lo, self.hi = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
        self.fingers = np.tile(self.open_q, (int(n), 1))

    def start(self, i: int) -> None:
        """Environment ``i`` starts Task B: the hidden joints read the open pose."""
        self.fingers[i] = self.open_q

    def commanded(self, i: int, action: np.ndarray) -> None:
        """The Task-B policy commanded ``action`` (28) in environment ``i``."""
        if self.active:
            j = 6 + self.hidden
            self.fingers[i, self.hidden] = np.clip(action[j], self.lo[j], self.hi[j])

    def obs(self, cs, data: mujoco.MjData, i: int) -> np.ndarray:
        """Environment ``i``'s Task-B observation (:func:`task_b_obs`, 33) as the policy reads
        it."""
        o = task_b_obs(cs, data)
        if self.active:
            o[6 + self.hidden] = self.fingers[i, self.hidden]
        return o


def stabilizer_obs(
    cs,
    data: mujoco.MjData,
    preserved: np.ndarray,
    prev_u: np.ndarray,
    base_action: np.ndarray,
    phase: tuple[float, float],
    contact_force: float,
    terms: np.ndarray | None = None,
) -> np.ndarray:
    """The stabilizer's observation (module docstring).  # (4 P + 53,)

    Args:
        preserved: indices into the finger joints of the preserved joints.  # (P,)
        terms: :func:`object_terms` of ``data`` if the caller has them already.
    """
    s = cs.scene
    qadr, dadr = s.finger_qpos_adr[preserved], s.finger_dof_adr[preserved]
    return np.concatenate(
        [
            data.qpos[qadr],
            data.qvel[dadr],
            object_terms(cs, data) if terms is None else terms,
            tip_distances(cs, data),
            contacts(cs, data, contact_force),
            data.qfrc_actuator[dadr],
            prev_u,
            base_action,
            phase,
        ]
    )


def task_b_residual_obs(
    cs,
    data: mujoco.MjData,
    held_pos: np.ndarray,
    prev_u: np.ndarray,
    base_action: np.ndarray,
    contact_force: float,
) -> np.ndarray:
    """The Task-B residual's observation (module docstring)."""
    terms = object_terms(cs, data)
    return np.concatenate(
        [
            task_b_obs(cs, data),
            terms,
            terms[:3] - held_pos,
            contacts(cs, data, contact_force),
            prev_u,
            base_action,
        ]
    )


@dataclass(frozen=True)
class RewardWeights:
    """The stabilizer's reward weights (module docstring)."""

    w_pos: float = 1.0
    s_pos: float = 0.01
    w_rot: float = 0.3
    s_rot: float = 0.2
    w_vel: float = 0.1
    w_res: float = 0.05
    w_smooth: float = 0.02
    w_drop: float = 10.0


@dataclass(frozen=True)
class TaskBWeights:
    """The Task-B residual's reward weights (module docstring)."""

    w_progress: float = 10.0
    w_success: float = 5.0
    w_dist: float = 10.0
    w_res: float = 0.05
    w_drop: float = 5.0


def stabilizer_reward(
    w: RewardWeights,
    displacement: float,
    rotation: float,
    speed: float,
    u: np.ndarray,
    prev_u: np.ndarray,
    dropped: bool,
) -> dict[str, float]:
    """The stabilizer's reward terms by name (their sum is the reward)."""
    return {
        "pos": w.w_pos * float(np.exp(-displacement / w.s_pos)),
        "rot": w.w_rot * float(np.exp(-rotation / w.s_rot)),
        "vel": -w.w_vel * speed,
        "res": -w.w_res * float(np.mean(u * u)),
        "smooth": -w.w_smooth * float(np.mean((u - prev_u) ** 2)),
        "drop": -w.w_drop * float(dropped),
    }


def task_b_reward(
    w: TaskBWeights,
    d_progress: float,
    success: bool,
    displacement: float,
    u: np.ndarray,
    dropped: bool,
    prev_displacement: float,
    cap: float,
) -> dict[str, float]:
    """The Task-B residual's reward terms by name (their sum is the reward).

    ``displacement`` and ``prev_displacement`` are this step's and the previous step's
    object-to-palm displacements [m], each capped at ``cap`` (the drop threshold) for the
    distance term (module docstring)."""
    d, d_prev = min(displacement, cap), min(prev_displacement, cap)
    return {
        "progress": w.w_progress * d_progress,
        "success": w.w_success * float(success),
        "dist": -w.w_dist * (d - d_prev),
        "res": -w.w_res * float(np.mean(u * u)),
        "drop": -w.w_drop * float(dropped),
    }


def held_offsets(cs, data: mujoco.MjData, held_pos: np.ndarray, held_quat: np.ndarray):
    """(displacement [m], rotation [rad]) of the object from its held palm-frame pose."""
    pos, quat = palm_offset(cs, data)
    return float(np.linalg.norm(pos - held_pos)), rotation_angle(quat, held_quat)


def held_displacement(cs, data: mujoco.MjData, held_pos: np.ndarray) -> float:
    """:func:`held_offsets`' displacement alone [m]."""
    return float(np.linalg.norm(_palm_position(cs, data) - held_pos))


@dataclass(frozen=True)
class Disturbance:
    """Random disturbances of stabilizer training (module docstring).

    Attributes:
        wrist_translation: offset bound per wrist axis [m].
        wrist_rotation: offset bound per wrist rotation axis [rad].
        interval: seconds between new targets and pushes.
        push_scale: push bound in units of the object's weight.
        finger_fraction: how far into their ranges released fingers move (0: stay at q_hold,
            1: anywhere in range).
    """

    wrist_translation: float = 0.08
    wrist_rotation: float = 0.3
    interval: float = 0.4
    push_scale: float = 0.3
    finger_fraction: float = 1.0

    def draw_wrist(self, rng: np.random.Generator, held: np.ndarray) -> np.ndarray:
        """A new wrist target around the held wrist.  # (6,)"""
        bound = np.r_[[self.wrist_translation] * 3, [self.wrist_rotation] * 3]
        return held + bound * rng.uniform(-1.0, 1.0, 6)

    def draw_fingers(
        self, rng: np.random.Generator, hold: np.ndarray, lo: np.ndarray, hi: np.ndarray
    ) -> np.ndarray:
        """New released-finger targets between ``hold`` and a uniform draw in range."""
        target = lo + (hi - lo) * rng.random(len(hold))
        return hold + self.finger_fraction * (target - hold)

    def draw_push(self, rng: np.random.Generator, weight: float) -> np.ndarray:
        """A push on the object: a uniform direction, size up to ``push_scale`` weights [N]."""
        d = rng.normal(size=3)
        d /= max(np.linalg.norm(d), 1e-12)
        return d * self.push_scale * weight * rng.random()
