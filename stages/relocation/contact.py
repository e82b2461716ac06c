"""Push-mode contact configurations and the planar quantities the relocation task uses.

Shared by synthesize (open-loop pushes), train (scripted demonstrations) and evaluate (the
scripted reference and the nearest-trajectory baseline).
"""

from __future__ import annotations

from typing import NamedTuple

import mujoco
import numpy as np

__all__ = ["ContactConfig", "planar_yaw", "push_direction", "quat_to_mat"]


class ContactConfig(NamedTuple):
    """A push-mode contact configuration (one row of the contacts artifact)."""

    config_id: int
    object_id: str
    hand_q: np.ndarray  # (n_action,) wrist 6 + finger joints
    object_pose: np.ndarray  # (7,) pos + quat wxyz
    in_contact: np.ndarray  # (F,) bool
    contact_normal_obj: np.ndarray  # (F, 3) outward normals, object frame


def planar_yaw(quat: np.ndarray) -> np.ndarray:
    """Yaw [rad] of wxyz quaternions about world z.  # (...,)"""
    w, x, y, z = np.moveaxis(np.asarray(quat), -1, 0)
    return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def quat_to_mat(quat: np.ndarray) -> np.ndarray:
    """Rotation matrix of a wxyz quaternion.  # (3, 3)"""
    out = np.zeros(9)
    mujoco.mju_quat2Mat(out, np.asarray(quat, dtype=np.float64))
    return out.reshape(3, 3)


def rest_up(rest_quat: np.ndarray) -> np.ndarray:
    """The object-frame direction that points up at the rest orientation ``rest_quat`` (wxyz).
    # (3,)

    An object's tilt is how far its rotation from rest carries this direction off the world
    vertical (:func:`tilt_cos`): turning about the vertical is no tilt whatever the rest pose
    (comparing the body z axes instead counts a lying object's yaw as tilt)."""
    return quat_to_mat(rest_quat)[2].copy()


def tilt_cos(rot: np.ndarray, up: np.ndarray) -> float:
    """Cosine of the tilt of an object at orientation ``rot`` (3, 3) whose :func:`rest_up`
    direction is ``up``."""
    return float(rot[2] @ up)


def push_direction(cfg: ContactConfig, spread_deg: float, rng: np.random.Generator) -> np.ndarray:
    """A planar push direction around the contacting pads' mean inward normal.  # (2,)"""
    rot = quat_to_mat(cfg.object_pose[3:])
    normals = cfg.contact_normal_obj[np.asarray(cfg.in_contact, bool)] @ rot.T
    inward = -normals[:, :2].sum(axis=0)
    base = np.arctan2(inward[1], inward[0]) if np.linalg.norm(inward) > 1e-9 else 0.0
    angle = base + np.deg2rad(spread_deg) * rng.uniform(-1.0, 1.0)
    return np.array([np.cos(angle), np.sin(angle)])
