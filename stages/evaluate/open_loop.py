"""The fair open-loop baseline: DexMove-Policy planned once at the start, run without feedback.

At the first call :class:`OpenLoopPlan` rolls the closed-loop planner out on an *imagined*
history for the whole time limit: every re-plan sees the hand states it commanded, the object
pose it would have if it moved rigidly with the wrist (planar position and yaw carried along
from the placement; the plan's assumption of perfect execution) and the placement's contacts,
forces and tactile fields held (no measurement after the start). The rollout then executes
that plan frame by frame; nothing measured after frame 0 reaches the policy.
"""

from __future__ import annotations

import math

import numpy as np

from stages.relocation.harness import Chunk, Planner

__all__ = ["OpenLoopPlan", "carried_pose"]


def carried_pose(pose0: np.ndarray, wrist0: np.ndarray, wrist: np.ndarray) -> np.ndarray:
    """The planar object pose (x, y [m], yaw [rad]) after the wrist moved from ``wrist0`` to
    ``wrist`` (x, y, z, roll, pitch, yaw), the object carried rigidly from ``pose0``.  # (3,)"""
    turn = float(wrist[5] - wrist0[5])
    c, s = math.cos(turn), math.sin(turn)
    rel = np.asarray(pose0[:2], np.float64) - np.asarray(wrist0[:2], np.float64)
    xy = np.asarray(wrist[:2], np.float64) + np.array(
        [c * rel[0] - s * rel[1], s * rel[0] + c * rel[1]]
    )
    yaw = math.atan2(math.sin(pose0[2] + turn), math.cos(pose0[2] + turn))
    return np.array([xy[0], xy[1], yaw], dtype=np.float32)


class OpenLoopPlan:
    """Plans once, at the first call, for ``frames`` frames; then replays the plan.

    Args:
        planner: DexMove's closed-loop planner (called on the imagined history only).
        frames: frames to plan (the rollout's time limit x fps).
        replan_every: frames of each imagined re-plan that are kept (the harness's).
    """

    def __init__(self, planner: Planner, frames: int, replan_every: int):
        self.planner, self.frames, self.every = planner, max(1, int(frames)), int(replan_every)
        self.plan: Chunk | None = None

    def _imagine(self, first: dict[str, np.ndarray], goal: np.ndarray) -> Chunk:
        pose0 = np.asarray(first["observation.object_pose_planar"], np.float64)
        wrist0 = np.asarray(first["observation.wrist"], np.float64)
        history = [first]
        joints, wrist = [], []
        while len(joints) < self.frames:
            chunk = self.planner(history, goal)
            for k in range(min(self.every, len(chunk.joints))):
                joints.append(chunk.joints[k])
                wrist.append(chunk.wrist[k])
                frame = dict(first)  # contacts, forces, tactile: the placement's, held
                frame["observation.finger_joints"] = np.asarray(chunk.joints[k], np.float32)
                frame["observation.wrist"] = np.asarray(chunk.wrist[k], np.float32)
                frame["observation.object_pose_planar"] = carried_pose(
                    pose0, wrist0, chunk.wrist[k]
                )
                history.append(frame)
        return Chunk(np.asarray(joints[: self.frames]), np.asarray(wrist[: self.frames]))

    def __call__(self, history: list[dict[str, np.ndarray]], goal: np.ndarray) -> Chunk:
        if self.plan is None:
            self.plan = self._imagine(history[0], goal)
        n = len(self.plan.joints)
        t = len(history) - 1  # frames executed so far
        idx = np.clip(np.arange(t, t + self.every), 0, n - 1)
        return Chunk(self.plan.joints[idx], self.plan.wrist[idx])
