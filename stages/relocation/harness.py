"""The relocation harness: closed-loop rollouts of a task (stages.relocation.task) in MuJoCo.

A rollout places the hand (a configuration from a policy's placement step), holds it for the
settle time, then runs at the dataset frame rate: every ``replan_every`` frames the policy gets
the live history (joints, wrist, planar object pose, fingertip contacts and force proxies from
MuJoCo's contacts, tactile fields from :class:`~stages.sim.tactile.TactilePads`) and returns an
action chunk whose first frames are tracked with position targets. A rollout succeeds as soon as
the object is within ``success_position`` and ``success_yaw`` of the goal (completion time),
and fails at ``max_time`` or when the object tips over.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import NamedTuple

import mujoco
import numpy as np

from stages.relocation.contact import planar_yaw, quat_to_mat, rest_up, tilt_cos
from stages.relocation.task import (
    EvaluationError,
    Task,
    TaskSpec,
    goal_errors,
    is_success,
    sample_goal,
    yaw_bin,
)
from stages.sim.scene import Scene
from stages.sim.tactile import TactilePads

__all__ = [
    "Chunk",
    "EvaluationError",
    "Rollout",
    "RolloutResult",
    "Simulation",
    "Task",
    "TaskSpec",
    "goal_errors",
    "is_success",
    "sample_goal",
    "yaw_bin",
]


class Chunk(NamedTuple):
    """Targets for the next frames (at least ``replan_every`` of them)."""

    joints: np.ndarray  # (K, J) finger joint targets [rad]
    wrist: np.ndarray  # (K, 6) wrist targets (x, y, z [m], roll, pitch, yaw [rad])


class RolloutResult(NamedTuple):
    """Outcome of one rollout."""

    success: bool
    reason: str  # "success", "timeout" or "tipped"
    completion_time: float  # [s] since the push began (max_time without success)
    position_error: float  # final [m]
    yaw_error: float  # final, absolute [deg]
    plan_times: list[float]  # wall time of each re-plan [s]
    frames: dict[str, np.ndarray]  # recorded frames, synthesize feature names


class Simulation:
    """Live MuJoCo state of one scene with the observations the policies read.

    Args:
        scene: the tabletop scene (its table friction already set).
        fps: control/observation rate [Hz].
        contact_tolerance: a fingertip within this distance of the object counts as touching [m]
            (the synthesize stage's value, so labels and live features agree).
    """

    def __init__(self, scene: Scene, fps: float, contact_tolerance: float):
        self.scene, self.model = scene, scene.model
        self.data = mujoco.MjData(scene.model)
        self.scratch = mujoco.MjData(scene.model)
        self.pads = TactilePads(scene)
        self.fps = fps
        self.frame_steps = max(1, round(1.0 / (fps * scene.model.opt.timestep)))
        self.tol = contact_tolerance
        m = scene.model
        self.geom_finger = np.full(m.ngeom, -1, dtype=np.int64)
        for f, body in enumerate(scene.tip_body_ids):
            self.geom_finger[m.geom_bodyid == body] = f
        self.is_object = m.geom_bodyid == scene.object_body_id
        hand_bodies = np.zeros(m.nbody, bool)
        for b in range(m.nbody):  # every body below the wrist mount is the hand's
            root = b
            while m.body_parentid[root] != 0:
                root = m.body_parentid[root]
            hand_bodies[b] = (
                root != 0 and b != scene.object_body_id and root != scene.object_body_id
            )
        self.is_hand = hand_bodies[m.geom_bodyid]
        self.oadr = scene.object_qpos_adr

    def tip_contacts(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """Per finger: touching the object, deepest penetration [m].  # (F,), (F,)"""
        f_n = len(self.scene.tip_body_ids)
        touching, depth = np.zeros(f_n, bool), np.zeros(f_n)
        n = data.ncon
        if n:
            geom, dist = data.contact.geom[:n], data.contact.dist[:n]
            for a, b in ((0, 1), (1, 0)):
                f = self.geom_finger[geom[:, a]]
                sel = (f >= 0) & self.is_object[geom[:, b]]
                np.maximum.at(depth, f[sel], np.maximum(0.0, -dist[sel]))
                touching[f[sel & (dist <= self.tol)]] = True
        return touching, depth

    def hand_touches_object(self, data: mujoco.MjData) -> bool:
        """Whether any hand geom is within the contact tolerance of the object."""
        n = data.ncon
        if not n:
            return False
        geom, dist = data.contact.geom[:n], data.contact.dist[:n]
        sel = (self.is_hand[geom[:, 0]] & self.is_object[geom[:, 1]]) | (
            self.is_hand[geom[:, 1]] & self.is_object[geom[:, 0]]
        )
        return bool((dist[sel] <= self.tol).any())

    def hand_penetration(self, data: mujoco.MjData) -> float:
        """Deepest penetration of a hand geom into the object or the table [m]."""
        n = data.ncon
        if not n:
            return 0.0
        geom, dist = data.contact.geom[:n], data.contact.dist[:n]
        other = self.is_object | (np.arange(self.model.ngeom) == self.scene.table_geom_id)
        sel = (self.is_hand[geom[:, 0]] & other[geom[:, 1]]) | (
            self.is_hand[geom[:, 1]] & other[geom[:, 0]]
        )
        return float(np.maximum(0.0, -dist[sel]).max()) if sel.any() else 0.0

    def self_penetration(self, hand: np.ndarray) -> float:
        """Deepest penetration of one hand geom into another (a finger into its neighbour or
        the palm) of a placement (kinematics only) [m]."""
        d = self._pose_hand(hand)
        n = d.ncon
        if not n:
            return 0.0
        geom, dist = d.contact.geom[:n], d.contact.dist[:n]
        sel = self.is_hand[geom[:, 0]] & self.is_hand[geom[:, 1]]
        return float(np.maximum(0.0, -dist[sel]).max()) if sel.any() else 0.0

    def check_placement(self, hand: np.ndarray) -> tuple[int, float]:
        """Touching fingertips and hand penetration of a placement (kinematics only)."""
        d = self._pose_hand(hand)
        return int(self.tip_contacts(d)[0].sum()), self.hand_penetration(d)

    def tip_distances(self, data: mujoco.MjData, distmax: float = 0.2) -> np.ndarray:
        """Signed distance of each fingertip to the object (``distmax`` if farther) [m].  # (F,)"""
        m, out = self.model, np.full(len(self.scene.tip_body_ids), distmax)
        obj = np.flatnonzero(self.is_object)
        for f, body in enumerate(self.scene.tip_body_ids):
            for g in np.flatnonzero(m.geom_bodyid == body):
                for o in obj:
                    out[f] = min(out[f], mujoco.mj_geomDistance(m, data, g, o, distmax, None))
        return out

    def _pose_hand(self, hand: np.ndarray) -> mujoco.MjData:
        d, s = self.scratch, self.scene
        mujoco.mj_resetData(self.model, d)
        d.qpos[s.wrist_qpos_adr], d.qpos[s.finger_qpos_adr] = hand[:6], hand[6:]
        d.qpos[self.oadr : self.oadr + 7] = s.object_rest_pose
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_collision(self.model, d)
        return d

    def placement_gap(self, hand: np.ndarray) -> float:
        """Smallest fingertip-object distance of a placement (kinematics only) [m]."""
        return float(self.tip_distances(self._pose_hand(hand)).min())

    def approach(
        self, hand: np.ndarray, max_travel: float, penetration_limit: float, step: float = 0.002
    ) -> np.ndarray:
        """Guarded approach: slide the wrist in the table plane toward the object until the hand
        (a fingertip or any other link) is within the contact tolerance (kinematics only).

        The direction points from the nearest fingertip to the object's centre. The slide stops
        before the hand would penetrate object or table deeper than ``penetration_limit``; a
        placement already in contact, or ``max_travel`` 0, is returned unchanged.

        Args:
            hand: the placement (wrist 6 + joints).  # (6 + J,)
            max_travel: longest slide [m].
            penetration_limit: deepest allowed hand penetration [m].
            step: slide increment [m].

        Returns:
            The approached placement.  # (6 + J,)
        """
        hand = np.asarray(hand, dtype=np.float64).copy()
        d = self._pose_hand(hand)
        dist = self.tip_distances(d)
        if max_travel <= 0 or dist.min() <= self.tol:
            return hand
        tip = d.xpos[self.scene.tip_body_ids[int(np.argmin(dist))], :2]
        u = self.scene.object_rest_pose[:2] - tip
        if np.linalg.norm(u) < 1e-9:
            return hand
        u = u / np.linalg.norm(u)
        best = hand
        for k in range(1, int(max_travel / step) + 1):
            cand = hand.copy()
            cand[:2] += k * step * u
            d = self._pose_hand(cand)
            if self.hand_penetration(d) > penetration_limit:
                break
            best = cand
            if self.hand_touches_object(d) or self.tip_distances(d).min() <= self.tol:
                break
        return best

    def push_alignment(self, hand: np.ndarray, direction: np.ndarray) -> float:
        """Cosine between the push a placement affords and a planar ``direction`` (kinematics
        only): the push runs from the fingertips nearest the object (within 1 cm of the
        closest) to the object's centre.  # (2,) direction"""
        d = self._pose_hand(hand)
        dist = self.tip_distances(d)
        near = dist <= dist.min() + 0.01
        tips = d.xpos[self.scene.tip_body_ids[near], :2].mean(axis=0)
        push = self.scene.object_rest_pose[:2] - tips
        want = np.asarray(direction, dtype=np.float64)[:2]
        return float(push @ want / max(np.linalg.norm(push) * np.linalg.norm(want), 1e-12))

    def retreat(
        self, hand: np.ndarray, penetration_limit: float, max_travel: float = 0.03, step=0.002
    ) -> np.ndarray:
        """Back a placement off until the hand penetrates object and table by at most
        ``penetration_limit`` [m] (kinematics only): each step moves the wrist ``step`` [m]
        away from the object's axis or up, whichever leaves less penetration; at most
        ``max_travel`` [m]. A placement within the limit is returned unchanged.  # (6 + J,)"""
        hand = np.asarray(hand, dtype=np.float64).copy()
        pen = self.hand_penetration(self._pose_hand(hand))
        centre = self.scene.object_rest_pose[:2]
        for _ in range(int(max_travel / step)):
            if pen <= penetration_limit:
                break
            tips = self._pose_hand(hand).xpos[self.scene.tip_body_ids, :2].mean(axis=0)
            out = tips - centre
            out = out / max(float(np.linalg.norm(out)), 1e-9)
            best = None
            for move in ((out[0], out[1], 0.0), (0.0, 0.0, 1.0)):
                cand = hand.copy()
                cand[:3] += step * np.asarray(move)
                p = self.hand_penetration(self._pose_hand(cand))
                if best is None or p < best[0]:
                    best = (p, cand)
            pen, hand = best
        return hand

    def place(self, hand: np.ndarray, settle_time: float) -> None:
        """Reset with the hand at ``hand`` (wrist 6 + joints), object at rest; hold it."""
        s = self.scene
        s.reset(self.data, q=hand[6:], wrist=hand[:6])
        self.pads.reset()
        for _ in range(round(settle_time / self.model.opt.timestep)):
            mujoco.mj_step(self.model, self.data)
        mujoco.mj_forward(self.model, self.data)

    def observe(self) -> dict[str, np.ndarray]:
        """The current frame's features (synthesize names)."""
        d, s = self.data, self.scene
        pose7 = d.qpos[self.oadr : self.oadr + 7].copy()
        touching, depth = self.tip_contacts(d)
        return {
            "observation.finger_joints": d.qpos[s.finger_qpos_adr].copy(),
            "observation.wrist": d.qpos[s.wrist_qpos_adr].copy(),
            "observation.object_pose": pose7,
            "observation.object_pose_planar": np.array(
                [pose7[0], pose7[1], float(planar_yaw(pose7[3:]))]
            ),
            "observation.contact": touching.astype(np.uint8),
            "observation.force": depth,
            "observation.tactile": self.pads.field(d),
        }

    def step(self, joints: np.ndarray, wrist: np.ndarray) -> None:
        """Track position targets for one frame."""
        self.scene.set_action(self.data, self.scene.pose_ctrl(self.scratch, joints, wrist))
        for _ in range(self.frame_steps):
            mujoco.mj_step(self.model, self.data)
        mujoco.mj_forward(self.model, self.data)

    def tilt(self) -> float:
        """Object tilt from its rest orientation [deg] (:func:`.contact.tilt_cos`)."""
        rot = quat_to_mat(self.data.qpos[self.oadr + 3 : self.oadr + 7])
        c = tilt_cos(rot, rest_up(self.scene.object_rest_pose[3:]))
        return math.degrees(math.acos(max(-1.0, min(1.0, c))))


Planner = Callable[[list[dict[str, np.ndarray]], np.ndarray], Chunk]


class Rollout:
    """Runs tasks in one :class:`Simulation`."""

    def __init__(self, sim: Simulation, cfg: TaskSpec):
        self.sim, self.cfg = sim, cfg

    def run(self, task: Task, hand: np.ndarray, plan: Planner) -> RolloutResult:
        """One rollout from placement ``hand`` with planner ``plan(history, goal) -> Chunk``."""
        cfg, sim = self.cfg, self.sim
        sim.place(hand, cfg.settle_time)
        history = [sim.observe()]
        n_frames = max(1, round(cfg.max_time * sim.fps))
        plan_times: list[float] = []
        targets: list[np.ndarray] = []
        reason, t_done = "timeout", cfg.max_time
        chunk, used = None, 0
        for t in range(n_frames):
            pos_err, yaw_err = goal_errors(history[-1]["observation.object_pose_planar"], task.goal)
            if is_success(pos_err, yaw_err, cfg):
                reason, t_done = "success", t / sim.fps
                break
            if sim.tilt() > cfg.max_tilt:
                reason = "tipped"
                break
            if chunk is None or used >= min(cfg.replan_every, len(chunk.joints)):
                t0 = time.perf_counter()
                chunk = plan(history, task.goal)
                plan_times.append(time.perf_counter() - t0)
                used = 0
            sim.step(chunk.joints[used], chunk.wrist[used])
            targets.append(np.concatenate([chunk.wrist[used], chunk.joints[used]]))
            used += 1
            history.append(sim.observe())
        pos_err, yaw_err = goal_errors(history[-1]["observation.object_pose_planar"], task.goal)
        frames = {k: np.stack([h[k] for h in history]) for k in history[0]}
        last = (
            targets[-1]
            if targets
            else np.concatenate(
                [history[-1]["observation.wrist"], history[-1]["observation.finger_joints"]]
            )
        )
        frames["action"] = np.stack([*targets, last]).astype(np.float32)
        frames["observation.goal_pose"] = np.repeat(task.goal[None], len(history), axis=0)
        return RolloutResult(
            reason == "success", reason, t_done, pos_err, yaw_err, plan_times, frames
        )
