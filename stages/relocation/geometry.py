"""Planar frames and scene turns of training samples: goals relative to a start pose, and
copies of contact-policy samples and DexMove-Policy windows with the whole scene turned about
the vertical (a symmetry of the flat, isotropic table).

Wrist coordinates are the hand's joint values: slides along the world axes relative to the
wrist origin ``hand_pos`` (world position at zero wrist action) and intrinsic x-y-z hinges.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = ["goal_in_start_frame", "goal_offset", "rotate_sample", "rotate_windows"]


def goal_in_start_frame(start: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """Goal poses relative to start poses, in the start frame (x, y [m], yaw [rad]).  # (N, 3)"""
    start, goal = np.atleast_2d(start), np.atleast_2d(goal)
    c, s = np.cos(start[:, 2]), np.sin(start[:, 2])
    d = goal[:, :2] - start[:, :2]
    dyaw = np.angle(np.exp(1j * (goal[:, 2] - start[:, 2])))
    return np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], dyaw], axis=1)


def goal_offset(start: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """Goal relative to the start in the table frame's axes (dx, dy [m], dyaw [rad]).  # (N, 3)

    The contact policy's goal: the same axes as its object cloud and wrist coordinates, so a
    rotation of the whole scene about the vertical rotates all three alike.
    """
    start, goal = np.atleast_2d(start), np.atleast_2d(goal)
    dyaw = np.angle(np.exp(1j * (goal[:, 2] - start[:, 2])))
    return np.column_stack([goal[:, :2] - start[:, :2], dyaw])


def rotate_sample(
    points: np.ndarray,
    goal: np.ndarray,
    hand: np.ndarray,
    angle: float,
    centre: np.ndarray,
    hand_pos: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A contact-policy sample with object, hand and goal turned by ``angle`` about the vertical.

    Args:
        points: object cloud, table frame [m].  # (P, 3)
        goal: :func:`goal_offset` of the push.  # (3,)
        hand: wrist (slides along world axes [m], intrinsic x-y-z hinges [rad]) + joints.
        angle: turn about world z [rad].
        centre: planar point the turn is about (the object's position) [m].  # (2,)
        hand_pos: world position of the wrist origin at zero wrist action [m].  # (3,)

    Returns:
        (points (P, 3), goal (3,), hand) of the turned scene.
    """
    c, s = np.cos(angle), np.sin(angle)
    rz = np.array([[c, -s], [s, c]])
    centre = np.asarray(centre, dtype=np.float64)[:2]
    pts = np.array(points, dtype=np.float64)
    pts[:, :2] = (pts[:, :2] - centre) @ rz.T + centre
    g = np.array(goal, dtype=np.float64)
    g[:2] = rz @ g[:2]
    h = np.array(hand, dtype=np.float64)
    origin = np.asarray(hand_pos, dtype=np.float64)[:2] + h[:2]
    h[:2] = rz @ (origin - centre) + centre - np.asarray(hand_pos, dtype=np.float64)[:2]
    rot = Rotation.from_euler("z", angle) * Rotation.from_euler("XYZ", h[3:6])
    h[3:6] = rot.as_euler("XYZ")
    return pts.astype(np.float32), g.astype(np.float32), h.astype(np.float32)


def _turn_wrist(wrist: np.ndarray, rz: Rotation, centre: np.ndarray, hand_pos: np.ndarray):
    """Wrist joint values (..., 6) of the wrist turned by ``rz`` about the vertical through
    ``centre`` (..., 2); Euler angles unwrapped along the second-to-last (time) axis."""
    w = np.array(wrist, dtype=np.float64)
    c, s = rz.as_matrix()[0, 0], rz.as_matrix()[1, 0]
    origin = hand_pos[:2] + w[..., :2] - centre
    w[..., 0] = c * origin[..., 0] - s * origin[..., 1] + centre[..., 0] - hand_pos[0]
    w[..., 1] = s * origin[..., 0] + c * origin[..., 1] + centre[..., 1] - hand_pos[1]
    shape = w.shape[:-1]
    euler = (rz * Rotation.from_euler("XYZ", w[..., 3:].reshape(-1, 3))).as_euler("XYZ")
    w[..., 3:] = np.unwrap(euler.reshape(*shape, 3), axis=-2)
    return w


def rotate_windows(
    arrays: Mapping[str, np.ndarray], angle: float, hand_pos: np.ndarray
) -> dict[str, np.ndarray]:
    """DexMove-Policy windows with the whole scene turned by ``angle`` [rad] about the vertical
    through each window's current object position (a symmetry of the flat, isotropic table).

    Wrist poses (slides and intrinsic x-y-z hinges, as :func:`rotate_sample`), object poses and
    goals turn; finger joints, contacts and forces are hand- or contact-frame quantities and
    stay. Keys as :func:`dexmove_arrays`.
    """
    hand_pos = np.asarray(hand_pos, dtype=np.float64)
    rz = Rotation.from_euler("z", angle)
    c, s = np.cos(angle), np.sin(angle)
    out = dict(arrays)
    pose = np.asarray(arrays["object_pose"], dtype=np.float64)  # (N, H, 3)
    centre = pose[:, -1, :2]  # (N, 2)

    def planar(p: np.ndarray, ctr: np.ndarray) -> np.ndarray:
        q = np.array(p, dtype=np.float64)
        d = q[..., :2] - ctr
        q[..., 0] = c * d[..., 0] - s * d[..., 1] + ctr[..., 0]
        q[..., 1] = s * d[..., 0] + c * d[..., 1] + ctr[..., 1]
        q[..., 2] = np.angle(np.exp(1j * (q[..., 2] + angle)))
        return q

    out["object_pose"] = planar(pose, centre[:, None]).astype(np.float32)
    out["goal"] = planar(arrays["goal"], centre).astype(np.float32)
    both = np.concatenate([arrays["wrist"], arrays["future_wrist"]], axis=1)  # (N, H + Tf, 6)
    turned = _turn_wrist(both, rz, centre[:, None], hand_pos).astype(np.float32)
    h = arrays["wrist"].shape[1]
    out["wrist"], out["future_wrist"] = turned[:, :h], turned[:, h:]
    return out
