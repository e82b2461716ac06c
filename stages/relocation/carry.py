"""The caging pinch of the scripted reference: a grasp-mode placement carried in the plane.

Why a pinch. A body of revolution cannot be turned by pushing: every normal force at its side
passes through its axis, so only fingertip friction turns it, and a one-sided push has almost
no normal load to carry that friction (the object slides away first). Pushing high on a tall
object also tips it (a can of 0.14 m tips once its contact is above ``R / mu`` ~ 6 cm). A
grasp-mode configuration of the contacts artifact (thumb opposing the fingers) closed a little
past contact squeezes the object from both sides: the squeeze is the normal load, the fingertip
friction it allows turns the object about its axis, the fingers on the far side push it, and the
hand holds it upright against the table friction at its base. The object keeps resting on the
table and slides (the wrist height is held, nothing is lifted).

- Placement (:func:`grasp_placement`): among the object's grasp configurations, those whose
  wrist hinges stay in range over the whole turn the goal needs (the wrist is a chain of
  limited hinges; a turn that runs into a limit stalls); then most touching pads (a
  thumb + one finger pinch is a hinge the object swings about). For a body of revolution
  (:func:`is_revolution`) the configuration is turned about the object's axis, an exact
  symmetry, so that the fingers push along the object-to-goal line (the thumb in front).
- Control (:class:`CarryPlanner`): the fingers close ``squeeze`` [rad] past the placement over
  the first frames (the scripted controller uses one value for every object,
  :data:`~stages.relocation.scripted.PINCH_SQUEEZE`, that its learned imitators can reproduce
  without knowing the mass; :func:`squeeze_for` scales it by mass instead), then
  the wrist moves the object in SE(2): along the object-to-goal line and about the object's
  current vertical axis by the remaining yaw (proportional, capped), from live object poses.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from stages.relocation.contact import ContactConfig, quat_to_mat
from stages.relocation.geometry import rotate_sample
from stages.relocation.harness import Chunk
from stages.relocation.tracking import WristTracker
from stages.sim.scene import Scene

__all__ = [
    "CarryPlanner",
    "grasp_placement",
    "is_revolution",
    "pinch_axis",
    "squeeze_for",
    "wrist_turn_feasible",
]

_TURN_PAST = math.radians(20.0)  # the turn check covers this overshoot [rad]


def is_revolution(scene: Scene, tol: float = 0.002) -> bool:
    """Whether the object's collision hulls form a body of revolution about its vertical axis.

    Every 1 mm height slice of the hull vertices must lie on one circle (radii within
    ``tol`` [m]) and some slice must hold at least 12 of them (a box's 4 corners also lie on
    a circle).
    """
    m = scene.model
    pts = []
    for g in np.flatnonzero(m.geom_bodyid == scene.object_body_id):
        collides = m.geom_contype[g] or m.geom_conaffinity[g]
        if m.geom_type[g] != mujoco.mjtGeom.mjGEOM_MESH or not collides:
            continue
        mid = m.geom_dataid[g]
        v = m.mesh_vert[m.mesh_vertadr[mid] : m.mesh_vertadr[mid] + m.mesh_vertnum[mid]]
        pts.append(v @ quat_to_mat(m.geom_quat[g]).T + m.geom_pos[g])
    if not pts:
        return False
    p = np.concatenate(pts)
    r = np.hypot(p[:, 0], p[:, 1])
    z = np.round(p[:, 2] / 0.001).astype(np.int64)
    many = False
    for zz in np.unique(z):
        rr = r[z == zz]
        if len(rr) >= 8 and rr.min() > tol and rr.max() - rr.min() > tol:
            return False
        many |= len(rr) >= 12
    return bool(many)


def pinch_axis(cfg: ContactConfig, thumb: int) -> float:
    """Planar direction [rad] the fingers push along (their mean inward normal minus the
    thumb's), world axes at the configuration's object pose. ``thumb`` is the thumb's pad
    index (the hand spec's ``thumb_index``)."""
    n = cfg.contact_normal_obj @ quat_to_mat(cfg.object_pose[3:]).T
    touch = np.asarray(cfg.in_contact, bool)
    fingers = -np.delete(n, thumb, axis=0)[np.delete(touch, thumb), :2].mean(axis=0)
    v = fingers + n[thumb, :2]
    return math.atan2(v[1], v[0])


def wrist_turn_feasible(hand: np.ndarray, turn: float, margin: float = 0.15) -> bool:
    """Whether turning the wrist by ``turn`` [rad] (and 20 deg past) about the vertical keeps
    its three hinges (intrinsic x-y-z, limited to +-pi) ``margin`` [rad] inside their range."""
    e = np.asarray(hand[3:6], dtype=np.float64)
    turns = np.linspace(0.0, turn + math.copysign(_TURN_PAST, turn), 24)
    # every intermediate orientation in one call (bit-identical to one call per angle)
    eulers = (Rotation.from_euler("z", turns[:, None]) * Rotation.from_euler("XYZ", e)).as_euler(
        "XYZ"
    )
    for new in eulers:
        e = e + np.angle(np.exp(1j * (new - e)))
        if np.abs(e).max() > math.pi - margin:
            return False
    return True


def grasp_placement(
    scene: Scene,
    configs: Sequence[ContactConfig],
    start: np.ndarray,
    goal: np.ndarray,
) -> np.ndarray | None:
    """The grasp configuration to carry the object with (None without a usable one).

    Args:
        scene: the evaluation scene.
        configs: grasp-mode configurations of the object (those with the thumb, the scene's
            hand spec's, and a finger touching are usable), at its rest pose.
        start: the object's planar start pose (x, y [m], yaw [rad]).  # (3,)
        goal: the planar goal pose.  # (3,)

    Returns:
        The placement (wrist 6 + finger joints) or None.  # (6 + J,)
    """
    thumb = scene.hand.thumb_index  # the spec's thumb, wherever it is listed
    usable = [c for c in configs if c.in_contact[thumb] and np.any(np.delete(c.in_contact, thumb))]
    if not usable:
        return None
    want = math.atan2(goal[1] - start[1], goal[0] - start[0])
    dyaw = math.atan2(math.sin(goal[2] - start[2]), math.cos(goal[2] - start[2]))
    revolution = is_revolution(scene)
    empty = np.zeros((1, 3), np.float32)
    best = None
    # most fingers first (stable: ties keep their order, so the winner is the same as in
    # config order); stop at the first feasible unflipped one of those, no key is smaller
    usable.sort(key=lambda c: -int(np.sum(c.in_contact)))
    floor = (False, -int(np.sum(usable[0].in_contact)), 0)
    for c in usable:
        turns = [0.0]
        if revolution:
            d = float(np.angle(np.exp(1j * (want - pinch_axis(c, thumb)))))
            turns = [d, float(np.angle(np.exp(1j * (d + math.pi))))]  # fingers, then thumb push
        for rank, d in enumerate(turns):
            centre = np.asarray(c.object_pose[:2], dtype=np.float64)
            _, _, hand = rotate_sample(empty, np.zeros(3), c.hand_q, d, centre, scene.hand_pos)
            hand = hand.astype(np.float64)
            key = (not wrist_turn_feasible(hand, dyaw), -int(np.sum(c.in_contact)), rank)
            if best is None or key < best[0]:
                best = (key, hand)
        if best[0] == floor:
            break
    return best[1]


def squeeze_for(scene: Scene, per_kg: float = 0.75, lo: float = 0.05, hi: float = 0.4) -> float:
    """Finger squeeze past contact [rad] for the scene's object: ``per_kg`` times its mass,
    within [lo, hi] (a 16 g marker is flicked away by a hard squeeze, a 0.4 kg can needs it)."""
    return float(np.clip(per_kg * scene.model.body_mass[scene.object_body_id], lo, hi))


class CarryPlanner:
    """Close the pinch, then move the wrist so the object follows toward the goal in SE(2).

    Args:
        scene: the evaluation scene.
        hand: the placement (wrist 6 + finger joints).  # (6 + J,)
        fps: control rate [Hz].
        frames: frames per chunk (the harness's ``replan_every``).
        squeeze: finger closing past the placement, per finger in joint space [rad].
        close_frames: frames over which the fingers close.
        speed: largest wrist speed [m/s].
        turn_rate: largest wrist turn rate [rad/s].
        gain: proportional gain of position and yaw errors [1/s].
    """

    def __init__(
        self,
        scene: Scene,
        hand: np.ndarray,
        fps: float,
        frames: int,
        squeeze: float = 0.3,
        close_frames: int = 4,
        speed: float = 0.15,
        turn_rate: float = 1.5,
        gain: float = 4.0,
    ):
        if squeeze < 0 or close_frames < 1 or min(speed, turn_rate, gain, fps) <= 0:
            raise ValueError(
                "need squeeze >= 0 [rad], close_frames >= 1 and positive speed [m/s], "
                f"turn_rate [rad/s], gain [1/s], fps [Hz]; got {squeeze}, {close_frames}, "
                f"{speed}, {turn_rate}, {gain}, {fps}"
            )
        self.open_joints = np.asarray(hand[6:], dtype=np.float64)
        closed = self.open_joints.copy()
        open_pose = scene.hand.pose_vector("open")
        for finger in scene.hand.fingers:  # each finger on along its own curl (open -> placed)
            idx = scene.hand.finger_action_indices(finger.name) - 6
            step = closed[idx] - open_pose[idx]
            norm = float(np.linalg.norm(step))
            if norm > 1e-6:
                closed[idx] += squeeze * step / norm
        self.closed = closed
        self.scene = scene
        self.fps, self.speed, self.turn_rate, self.gain = fps, speed, turn_rate, gain
        self.track = WristTracker(scene, hand, fps, speed, turn_rate, gain)
        self.frames, self.close_frames = frames, close_frames
        self.frame = 0

    def take_over(self, wrist: np.ndarray, joints: np.ndarray, frame: int) -> CarryPlanner:
        """Continue from a commanded hand state another controller reached ``frame`` frames
        after this planner's placement (an expert taking over, DAgger-style): the wrist tracks
        on from ``wrist`` (6,), the fingers close from ``joints`` (J,) to this pinch's closed
        posture over the closing frames left (at least one). Returns ``self``."""
        wrist = np.asarray(wrist, dtype=np.float64)
        self.open_joints = np.asarray(joints, dtype=np.float64).copy()
        hand = np.concatenate([wrist, self.open_joints])
        self.track = WristTracker(self.scene, hand, self.fps, self.speed, self.turn_rate, self.gain)
        self.close_frames = max(1, self.close_frames - int(frame))
        self.frame = 0
        return self

    def __call__(self, history: list[dict[str, np.ndarray]], goal: np.ndarray) -> Chunk:
        pose = history[-1]["observation.object_pose_planar"]
        wrist, joints = [], []
        for _ in range(self.frames):
            self.frame += 1
            if self.frame <= self.close_frames:
                a = self.frame / self.close_frames
                joints.append(self.open_joints + a * (self.closed - self.open_joints))
                wrist.append(self.track.wrist())
                continue
            self.track.advance(pose, goal)
            wrist.append(self.track.wrist())
            joints.append(self.closed)
            # the chunk is open-loop: its frames share one observation
        return Chunk(np.stack(joints), np.stack(wrist))
