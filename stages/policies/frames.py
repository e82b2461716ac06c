"""The object-centric frame of DexMove-Policy: hand and object states relative to the object.

The frame of a window is the *current* object pose (the last history frame): origin at the
object's planar position, x axis along its yaw. Planar poses, the goal and the wrist (its
world position and orientation) are expressed in it, and the predicted wrist chunk is mapped
back. A policy that only sees this frame is exactly invariant to where on the table the task
is and to turning the whole scene about the vertical (a symmetry of the flat, isotropic
table), so it never has to learn either from data.

Wrist coordinates are the hand's joint values: slides along the world axes relative to the
wrist origin ``origin`` (world position at zero wrist action) and intrinsic x-y-z hinges.
Everything here is torch, so the network's features and its sampler share one code path in
training and evaluation.
"""

from __future__ import annotations

import torch

from stages.policies.common import wrap_angle

__all__ = [
    "euler_to_matrix",
    "matrix_to_euler",
    "planar_in_frame",
    "rotation_6d",
    "rotation_exp",
    "rotation_log",
    "wrist_from_frame",
    "wrist_in_frame",
]


def _rot(axis: int, a: torch.Tensor) -> torch.Tensor:
    c, s = torch.cos(a), torch.sin(a)
    one, zero = torch.ones_like(a), torch.zeros_like(a)
    rows = {
        0: ((one, zero, zero), (zero, c, -s), (zero, s, c)),
        1: ((c, zero, s), (zero, one, zero), (-s, zero, c)),
        2: ((c, -s, zero), (s, c, zero), (zero, zero, one)),
    }[axis]
    return torch.stack([torch.stack(r, dim=-1) for r in rows], dim=-2)


def euler_to_matrix(euler: torch.Tensor) -> torch.Tensor:
    """Rotation matrices of intrinsic x-y-z angles [rad].  # (..., 3) -> (..., 3, 3)"""
    return _rot(0, euler[..., 0]) @ _rot(1, euler[..., 1]) @ _rot(2, euler[..., 2])


def matrix_to_euler(rot: torch.Tensor) -> torch.Tensor:
    """Intrinsic x-y-z angles [rad] of rotation matrices.  # (..., 3, 3) -> (..., 3)"""
    pitch = torch.asin(torch.clamp(rot[..., 0, 2], -1.0, 1.0))
    roll = torch.atan2(-rot[..., 1, 2], rot[..., 2, 2])
    yaw = torch.atan2(-rot[..., 0, 1], rot[..., 0, 0])
    return torch.stack([roll, pitch, yaw], dim=-1)


def rotation_6d(rot: torch.Tensor) -> torch.Tensor:
    """The first two columns of rotation matrices, a continuous encoding.  # (..., 6)"""
    return torch.cat([rot[..., :, 0], rot[..., :, 1]], dim=-1)


def rotation_log(rot: torch.Tensor) -> torch.Tensor:
    """Rotation vectors (axis times angle [rad], angle in [0, pi]) of rotation matrices, the
    inverse of :func:`rotation_exp` (at pi either axis sign).  # (..., 3, 3) -> (..., 3)"""
    axis = torch.stack(
        [
            rot[..., 2, 1] - rot[..., 1, 2],
            rot[..., 0, 2] - rot[..., 2, 0],
            rot[..., 1, 0] - rot[..., 0, 1],
        ],
        dim=-1,
    )  # 2 sin(angle) * unit axis
    trace = rot[..., 0, 0] + rot[..., 1, 1] + rot[..., 2, 2]
    angle = torch.atan2(torch.linalg.norm(axis, dim=-1), trace - 1.0)
    s = torch.sin(angle)
    small = s.abs() < 1e-6  # angle near 0: the factor angle / (2 sin angle) tends to 1/2
    factor = torch.where(small, 0.5 + angle**2 / 12.0, angle / (2.0 * torch.where(small, 1.0, s)))
    vec = factor[..., None] * axis
    # near pi the antisymmetric part vanishes: the axis u comes from the symmetric part,
    # (R + R^T) / 2 = cos(angle) I + (1 - cos(angle)) u u^T, its largest column, signed as axis
    cos = torch.cos(angle)[..., None, None]
    eye = torch.eye(3, dtype=rot.dtype, device=rot.device)
    uu = ((rot + rot.transpose(-1, -2)) / 2 - cos * eye) / torch.clamp(1 - cos, min=1e-12)
    k = torch.diagonal(uu, dim1=-2, dim2=-1).argmax(dim=-1)
    col = torch.gather(uu, -1, k[..., None, None].expand(*uu.shape[:-1], 1))[..., 0]
    u = col / torch.clamp(torch.linalg.norm(col, dim=-1, keepdim=True), min=1e-12)
    u = torch.where((u * axis).sum(-1, keepdim=True) < 0, -u, u)
    near_pi = (angle > torch.pi - 1e-3)[..., None]
    return torch.where(near_pi, angle[..., None] * u, vec)


def rotation_exp(vec: torch.Tensor) -> torch.Tensor:
    """Rotation matrices of rotation vectors (Rodrigues).  # (..., 3) -> (..., 3, 3)"""
    angle = torch.linalg.norm(vec, dim=-1)[..., None, None]
    zero = torch.zeros_like(vec[..., 0])
    k = torch.stack(
        [
            torch.stack([zero, -vec[..., 2], vec[..., 1]], dim=-1),
            torch.stack([vec[..., 2], zero, -vec[..., 0]], dim=-1),
            torch.stack([-vec[..., 1], vec[..., 0], zero], dim=-1),
        ],
        dim=-2,
    )  # the cross-product matrix of vec
    small = angle < 1e-6
    safe = torch.where(small, torch.ones_like(angle), angle)
    a = torch.where(small, 1.0 - angle**2 / 6.0, torch.sin(safe) / safe)
    b = torch.where(small, 0.5 - angle**2 / 24.0, (1.0 - torch.cos(safe)) / safe**2)
    eye = torch.eye(3, dtype=vec.dtype, device=vec.device).expand_as(k)
    return eye + a * k + b * (k @ k)


def _turn_xy(xy: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
    c, s = torch.cos(yaw), torch.sin(yaw)
    return torch.stack([c * xy[..., 0] - s * xy[..., 1], s * xy[..., 0] + c * xy[..., 1]], -1)


def planar_in_frame(pose: torch.Tensor, ref: torch.Tensor) -> torch.Tensor:
    """Planar poses (x, y [m], yaw [rad]) in the frame of planar pose ``ref``.

    Args:
        pose: poses, any leading shape.  # (..., 3)
        ref: frame poses, broadcastable to ``pose``.  # (..., 3)

    Returns:
        (x, y [m] in the frame, yaw relative to the frame's, wrapped).  # (..., 3)
    """
    xy = _turn_xy(pose[..., :2] - ref[..., :2], -ref[..., 2])
    return torch.cat([xy, wrap_angle(pose[..., 2:3] - ref[..., 2:3])], dim=-1)


def wrist_in_frame(
    wrist: torch.Tensor, ref: torch.Tensor, origin: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Wrist joint values as a pose in the frame of planar pose ``ref``.

    Args:
        wrist: slides x, y, z [m] (relative to ``origin``) and x-y-z hinges [rad].  # (..., 6)
        ref: frame poses (x, y [m], yaw [rad]), broadcastable.  # (..., 3)
        origin: world position of the wrist at zero action [m].  # (3,)

    Returns:
        (position in the frame (x, y [m]; z as the slide) (..., 3), rotation in the frame
        (..., 3, 3)).
    """
    xy = _turn_xy(wrist[..., :2] + origin[:2] - ref[..., :2], -ref[..., 2])
    pos = torch.cat([xy, wrist[..., 2:3]], dim=-1)
    rot = _rot(2, -ref[..., 2]) @ euler_to_matrix(wrist[..., 3:6])
    return pos, rot


def wrist_from_frame(
    pos: torch.Tensor, euler: torch.Tensor, ref: torch.Tensor, origin: torch.Tensor, near
) -> torch.Tensor:
    """Wrist joint values of a pose given in the frame of ``ref`` (inverse of
    :func:`wrist_in_frame`); hinge angles unwrapped to lie within pi of ``near``.

    Args:
        pos: position in the frame [m].  # (..., 3)
        euler: intrinsic x-y-z angles in the frame [rad].  # (..., 3)
        ref: frame poses, broadcastable.  # (..., 3)
        origin: world position of the wrist at zero action [m].  # (3,)
        near: hinge angles to unwrap toward [rad], broadcastable.  # (..., 3)

    Returns:
        Wrist joint values (slides [m], hinges [rad]).  # (..., 6)
    """
    xy = _turn_xy(pos[..., :2], ref[..., 2]) + ref[..., :2] - origin[:2]
    rot = _rot(2, ref[..., 2]) @ euler_to_matrix(euler)
    angles = matrix_to_euler(rot)
    angles = near + wrap_angle(angles - near)
    return torch.cat([xy, pos[..., 2:3], angles], dim=-1)
