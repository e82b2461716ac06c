"""The commanded wrist of a planar relocation, shared by the scripted controllers.

Every frame the wrist moves along the current object-to-goal line (proportional to the
position error, at most ``speed``) and turns about the object's current vertical axis by the
remaining yaw error (proportional, at most ``turn_rate``),
carrying its position round with the turn, so a hand in contact keeps its contacts.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from stages.sim.scene import Scene

__all__ = ["WristTracker"]


class WristTracker:
    """Proportional planar tracking of an object's goal pose by the wrist.

    Args:
        scene: the evaluation scene (its ``hand_pos`` is the wrist slide origin).
        hand: the placement (wrist 6 + finger joints).  # (6 + J,)
        fps: control rate [Hz].
        speed: largest wrist speed [m/s].
        turn_rate: largest wrist turn rate [rad/s].
        gain: proportional gain of position and yaw errors [1/s].
    """

    def __init__(
        self,
        scene: Scene,
        hand: np.ndarray,
        fps: float,
        speed: float,
        turn_rate: float,
        gain: float,
    ):
        self.hand_pos = np.asarray(scene.hand_pos, dtype=np.float64)
        self.origin = self.hand_pos + np.asarray(hand[:3], dtype=np.float64)  # commanded
        self.rot = Rotation.from_euler("XYZ", hand[3:6])
        self.euler = np.asarray(hand[3:6], dtype=np.float64)
        self.dt = 1.0 / fps
        self.speed, self.turn_rate, self.gain = speed, turn_rate, gain

    def advance(self, pose: np.ndarray, goal: np.ndarray) -> None:
        """One frame toward ``goal`` from the object's planar ``pose`` (x, y [m], yaw [rad])."""
        err = np.asarray(goal[:2], dtype=np.float64) - pose[:2]
        step = self.gain * self.dt * err
        cap = self.speed * self.dt
        if np.linalg.norm(step) > cap:
            step *= cap / np.linalg.norm(step)
        dyaw = math.atan2(math.sin(goal[2] - pose[2]), math.cos(goal[2] - pose[2]))
        lim = self.turn_rate * self.dt
        turn = float(np.clip(self.gain * self.dt * dyaw, -lim, lim))
        c, s = math.cos(turn), math.sin(turn)
        rel = self.origin[:2] - pose[:2]
        self.origin[:2] = pose[:2] + np.array([c * rel[0] - s * rel[1], s * rel[0] + c * rel[1]])
        self.origin[:2] += step
        self.rot = Rotation.from_euler("z", turn) * self.rot
        self.euler = self.euler + np.angle(np.exp(1j * (self.rot.as_euler("XYZ") - self.euler)))

    def wrist(self, origin: np.ndarray | None = None) -> np.ndarray:
        """The wrist target: position relative to the slide origin, Euler angles.  # (6,)

        Args:
            origin: a commanded position other than the tracked one [m] (e.g. pressed in).
        """
        at = self.origin if origin is None else origin
        return np.concatenate([at - self.hand_pos, self.euler])
