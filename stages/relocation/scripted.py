"""A scripted, privileged relocation controller: the feasibility reference of the harness.

It is no learned method and sees what no policy is given: the held-out object's own push-mode
contact configurations from the contacts artifact (IK placements of its pads on the object's
surface) and the exact object pose at every frame. It answers one question: with this hand,
scene, goal distribution and ``max_time``, can a controller that knows everything relocate the
object at all? If it cannot, the task parameters or the simulation are the problem, not the
learned policies.

- Placement: the configuration whose contacting pads' mean inward normal is nearest to the
  object-to-goal direction, turned about the object's vertical axis so that it points exactly
  along it (:func:`~stages.relocation.geometry.rotate_sample`; exact for bodies of revolution).
- Control: every re-plan, the commanded wrist moves along the current object-to-goal line
  (proportional, at most ``speed``) and turns about the object's current vertical axis by the
  remaining yaw error (at most ``turn_rate``); the fingers hold the placement.

That one-sided push cannot turn a body of revolution (normal forces pass through its axis) and
tips tall objects, so :func:`scripted_controller` prefers the caging pinch of
:mod:`~stages.relocation.carry` (a grasp-mode configuration squeezed and carried while the object
slides on the table) and falls back to the push only for objects without a grasp configuration.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from stages.relocation.carry import CarryPlanner, grasp_placement, squeeze_for
from stages.relocation.contact import ContactConfig, push_direction
from stages.relocation.geometry import rotate_sample
from stages.relocation.harness import Chunk
from stages.relocation.task import PINCH_SQUEEZE
from stages.relocation.tracking import WristTracker
from stages.sim.scene import Scene

__all__ = [
    "PINCH_SQUEEZE",
    "ScriptedControl",
    "ScriptedPlanner",
    "scripted_controller",
    "scripted_placement",
]


def _inward_angle(cfg: ContactConfig) -> float:
    return float(np.arctan2(*push_direction(cfg, 0.0, np.random.default_rng(0))[::-1]))


def scripted_placement(
    scene: Scene, configs: Sequence[ContactConfig], start: np.ndarray, goal: np.ndarray
) -> np.ndarray:
    """The contact configuration best aligned with the push the goal needs, turned onto it.

    Args:
        scene: the evaluation scene (its ``hand_pos`` is the wrist slide origin).
        configs: push-mode configurations of the object, at its rest pose.
        start: the object's planar start pose (x, y [m], yaw [rad]).  # (3,)
        goal: the planar goal pose.  # (3,)

    Returns:
        The placement (wrist 6 + finger joints).  # (6 + J,)
    """
    if not configs:
        raise ValueError("scripted placement needs at least one push configuration")
    want = math.atan2(goal[1] - start[1], goal[0] - start[0])
    angles = np.array([_inward_angle(c) for c in configs])
    diff = np.angle(np.exp(1j * (want - angles)))
    k = int(np.argmin(np.abs(diff)))
    c = configs[k]
    centre = np.asarray(c.object_pose[:2], dtype=np.float64)
    empty = np.zeros((1, 3), np.float32)
    _, _, hand = rotate_sample(empty, np.zeros(3), c.hand_q, float(diff[k]), centre, scene.hand_pos)
    return hand.astype(np.float64)


class ScriptedPlanner:
    """Proportional wrist pushes along the object-to-goal line, turning about the object.

    Args:
        scene: the evaluation scene.
        hand: the placement (wrist 6 + finger joints).  # (6 + J,)
        fps: control rate [Hz].
        frames: frames per chunk (the harness's ``replan_every``).
        speed: largest wrist speed [m/s].
        turn_rate: largest wrist turn rate [rad/s].
        gain: proportional gain of position and yaw errors [1/s].
        press: the commanded wrist sits this far past its tracked pose toward the object's
            axis, so the contacts carry a normal force (and friction) while turning [m].
    """

    def __init__(
        self,
        scene: Scene,
        hand: np.ndarray,
        fps: float,
        frames: int,
        speed: float = 0.15,
        turn_rate: float = 1.5,
        gain: float = 4.0,
        press: float = 0.0,
    ):
        self.joints = np.asarray(hand[6:], dtype=np.float64)
        self.track = WristTracker(scene, hand, fps, speed, turn_rate, gain)
        self.frames, self.press = frames, press

    def __call__(self, history: list[dict[str, np.ndarray]], goal: np.ndarray) -> Chunk:
        pose = history[-1]["observation.object_pose_planar"]
        wrist, joints = [], []
        for _ in range(self.frames):
            self.track.advance(pose, goal)
            toward = pose[:2] - self.track.origin[:2]
            cmd = self.track.origin.copy()
            cmd[:2] += self.press * toward / max(float(np.linalg.norm(toward)), 1e-9)
            wrist.append(self.track.wrist(cmd))
            joints.append(self.joints)
            # the next frame's errors are the same observation: the chunk is open-loop
        return Chunk(np.stack(joints), np.stack(wrist))


class ScriptedControl(NamedTuple):
    """A scripted rollout's placement and planner."""

    hand: np.ndarray  # (6 + J,) placement: wrist 6 + finger joints
    planner: ScriptedPlanner | CarryPlanner
    mode: str  # "grasp" (caging pinch, carried) or "push"


def scripted_controller(
    scene: Scene,
    push: Sequence[ContactConfig],
    grasp: Sequence[ContactConfig],
    start: np.ndarray,
    goal: np.ndarray,
    fps: float,
    frames: int,
    squeeze: float | None = PINCH_SQUEEZE,
) -> ScriptedControl:
    """The privileged reference for one task: the caging pinch of a grasp configuration where
    the object has one (:func:`~stages.relocation.carry.grasp_placement`), else the push.

    Args:
        scene: the evaluation scene.
        push: the object's push-mode configurations.
        grasp: the object's grasp-mode configurations (may be empty).
        start: the object's planar start pose (x, y [m], yaw [rad]).  # (3,)
        goal: the planar goal pose.  # (3,)
        fps: control rate [Hz].
        frames: frames per chunk (the harness's ``replan_every``).
        squeeze: finger closing past the pinch placement [rad]; None: by the object's mass
            (:func:`~stages.relocation.carry.squeeze_for`).

    Raises:
        ValueError: if the object has neither kind of configuration.
    """
    hand = grasp_placement(scene, grasp, start, goal) if grasp else None
    if hand is not None:
        squeeze = squeeze_for(scene) if squeeze is None else squeeze
        return ScriptedControl(hand, CarryPlanner(scene, hand, fps, frames, squeeze), "grasp")
    if not push:
        raise ValueError("scripted control needs a push or a grasp configuration of the object")
    hand = scripted_placement(scene, push, start, goal)
    return ScriptedControl(hand, ScriptedPlanner(scene, hand, fps, frames), "push")
