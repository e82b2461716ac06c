"""Fingers and object of a held scene: which finger each body and geom belongs to, the normal
force each finger presses on the object with, and the object's pose."""

from __future__ import annotations

import mujoco
import numpy as np

from stages.sim.scene import Scene

__all__ = ["FingerMap", "finger_forces", "object_pose", "rotation_angle"]


class FingerMap:
    """Which finger each body and geom of a scene belongs to (-1: none), and the object geoms.

    Args:
        scene: the scene.
    """

    def __init__(self, scene: Scene):
        model = scene.model
        body_finger = np.full(model.nbody, -1, dtype=int)
        for i, finger in enumerate(scene.hand.fingers):
            for joint in finger.joints:
                body_finger[model.jnt_bodyid[model.joint(joint).id]] = i
        # bodies below a finger's joints (e.g. a distal body without its own joint)
        for b in range(1, model.nbody):
            parent = model.body_parentid[b]
            if body_finger[b] < 0 and body_finger[parent] >= 0:
                body_finger[b] = body_finger[parent]
        self.body_finger = body_finger
        self.geom_finger = body_finger[model.geom_bodyid]
        self.object_geom = model.geom_bodyid == scene.object_body_id
        self.n_fingers = len(scene.hand.fingers)


def finger_forces(scene: Scene, data: mujoco.MjData, fmap: FingerMap) -> np.ndarray:
    """Total normal contact force between each finger and the object [N].

    Returns:
        (F,) forces in finger order.
    """
    out = np.zeros(fmap.n_fingers)
    wrench = np.zeros(6)
    for i in range(data.ncon):
        c = data.contact[i]
        g1, g2 = c.geom1, c.geom2
        if fmap.object_geom[g1]:
            finger = fmap.geom_finger[g2]
        elif fmap.object_geom[g2]:
            finger = fmap.geom_finger[g1]
        else:
            continue
        if finger < 0 or c.efc_address < 0:
            continue
        mujoco.mj_contactForce(scene.model, data, i, wrench)
        out[finger] += wrench[0]
    return out


def object_pose(scene: Scene, data: mujoco.MjData) -> np.ndarray:
    """The object's (x, y, z, qw, qx, qy, qz).  # (7,)"""
    adr = scene.object_qpos_adr
    return data.qpos[adr : adr + 7].copy()


def rotation_angle(q1: np.ndarray, q2: np.ndarray) -> float:
    """Angle between two unit quaternions (w, x, y, z) [rad]."""
    dot = abs(float(np.dot(q1, q2)) / (np.linalg.norm(q1) * np.linalg.norm(q2)))
    return 2.0 * float(np.arccos(min(1.0, dot)))
