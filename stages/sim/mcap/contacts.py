"""Contact markers: MuJoCo contacts as points and force arrows in a ``foxglove.SceneUpdate``.

Used by :mod:`stages.sim.mcap.writer` for the ``/contacts`` topic. Any force proxy (for example
fingertip penetration depth) can be drawn by filling :class:`ContactMarkers` directly.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import mujoco
import numpy as np
from foxglove.messages import (
    ArrowPrimitive,
    Color,
    Pose,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    SpherePrimitive,
    Timestamp,
    Vector3,
)

__all__ = [
    "CONTACT_ENTITY_ID",
    "ContactMarkerError",
    "ContactMarkers",
    "arrow_quaternions",
    "contact_update",
    "contacts_from_data",
]

CONTACT_ENTITY_ID = "contacts"
POINT_DIAMETER = 0.006  # [m]
SHAFT_DIAMETER = 0.002  # [m]
HEAD_DIAMETER = 0.005  # [m]
MAX_HEAD_LENGTH = 0.01  # [m]
_ARROW_COLOR = Color(r=1.0, g=0.45, b=0.0, a=1.0)
_POINT_COLOR = Color(r=0.9, g=0.1, b=0.1, a=1.0)
_IDENTITY = Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
_DOT = Vector3(x=POINT_DIAMETER, y=POINT_DIAMETER, z=POINT_DIAMETER)


class ContactMarkerError(ValueError):
    """Contact markers with inconsistent shapes."""


class ContactMarkers(NamedTuple):
    """Contacts to draw in one frame."""

    positions: np.ndarray  # (K, 3) contact points in the world frame [m]
    normals: np.ndarray  # (K, 3) directions of the drawn force (need not be unit), world frame
    magnitudes: np.ndarray  # (K,) force or force-proxy magnitudes, >= 0 [N or proxy units]


def contacts_from_data(
    model: mujoco.MjModel, data: mujoco.MjData, body_filter: Sequence[int] | None = None
) -> ContactMarkers:
    """Contact points, normals and normal-force magnitudes from ``mujoco.mj_contactForce``.

    Args:
        model: the compiled model.
        data: simulation data after ``mj_forward``/``mj_step``.
        body_filter: body ids; keep only contacts that involve one of them. Normals then point
            along the force acting *on* the filtered body. Without a filter, normals follow
            MuJoCo's convention (force on geom2's body, pointing from geom1 to geom2).

    Returns:
        ContactMarkers with magnitudes in [N].
    """
    ncon = int(data.ncon)
    if ncon == 0:
        return ContactMarkers(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0))
    con = data.contact
    normals = con.frame[:ncon, :3].copy()  # (K, 3)
    if body_filter is None:
        index = list(range(ncon))
    else:
        wanted = {int(b) for b in body_filter}
        if any(not 0 <= b < model.nbody for b in wanted):
            raise ContactMarkerError(f"body_filter ids must be in [0, {model.nbody - 1}]")
        body1 = model.geom_bodyid[con.geom1[:ncon]].tolist()
        body2 = model.geom_bodyid[con.geom2[:ncon]].tolist()
        index = []
        for i, (b1, b2) in enumerate(zip(body1, body2, strict=True)):
            if b2 in wanted:
                index.append(i)
            elif b1 in wanted:
                # The frame normal points from geom1 to geom2: geom1's body feels the opposite.
                normals[i] *= -1.0
                index.append(i)
    magnitudes = np.zeros(len(index))
    wrench = np.zeros(6)
    for k, i in enumerate(index):
        mujoco.mj_contactForce(model, data, i, wrench)
        magnitudes[k] = max(wrench[0], 0.0)
    return ContactMarkers(con.pos[index], normals[index], magnitudes)


def arrow_quaternions(normals: np.ndarray) -> np.ndarray:
    """Quaternions (x, y, z, w) rotating +x, the Foxglove arrow axis, onto each normal.

    Args:
        normals: directions, any non-zero length.  # (K, 3)

    Returns:
        Unit quaternions in Foxglove's x-y-z-w order.  # (K, 4)
    """
    n = normals / np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    q = np.stack([np.zeros(len(n)), -n[:, 2], n[:, 1], 1.0 + n[:, 0]], axis=1)
    opposite = q[:, 3] < 1e-9  # normal along -x: half turn about z
    q[opposite] = (0.0, 0.0, 1.0, 0.0)
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def _arrow_quat(nx: float, ny: float, nz: float) -> tuple[float, float, float, float]:
    """Scalar :func:`arrow_quaternions` for one normal (a few contacts a frame: no numpy)."""
    norm = math.sqrt(nx * nx + ny * ny + nz * nz)
    if norm < 1e-12:
        return 0.0, 0.0, 0.0, 1.0
    nx, ny, nz = nx / norm, ny / norm, nz / norm
    w = 1.0 + nx
    if w < 1e-9:
        return 0.0, 0.0, 1.0, 0.0
    q = math.sqrt(ny * ny + nz * nz + w * w)
    return 0.0, -nz / q, ny / q, w / q


def contact_update(
    contacts: ContactMarkers | None, frame_id: str, t_ns: int, arrow_scale: float
) -> bytes:
    """An encoded ``foxglove.SceneUpdate`` replacing the ``contacts`` entity: a dot per contact
    and an arrow per contact with positive magnitude (length ``magnitude * arrow_scale``).
    Contacts with non-finite values are dropped.

    Args:
        contacts: markers in the world frame, or None for no contacts.
        frame_id: the world frame id.
        t_ns: message time [ns].
        arrow_scale: arrow length per unit magnitude [m/N].
    """
    arrows, spheres = [], []
    if contacts is not None:
        pos = np.asarray(contacts.positions, dtype=float).reshape(-1, 3).tolist()  # (K, 3)
        nrm = np.asarray(contacts.normals, dtype=float).reshape(-1, 3).tolist()  # (K, 3)
        mag = np.asarray(contacts.magnitudes, dtype=float).reshape(-1).tolist()  # (K,)
        if not len(pos) == len(nrm) == len(mag):
            raise ContactMarkerError(
                f"contacts need equal lengths, got positions {len(pos)}, normals {len(nrm)}, "
                f"magnitudes {len(mag)}"
            )
        finite = math.isfinite
        for (x, y, z), (nx, ny, nz), m in zip(pos, nrm, mag, strict=True):
            if not (finite(x + y + z) and finite(nx + ny + nz) and finite(m)):
                continue
            point = Vector3(x=x, y=y, z=z)
            spheres.append(
                SpherePrimitive(
                    pose=Pose(position=point, orientation=_IDENTITY), size=_DOT, color=_POINT_COLOR
                )
            )
            size = m * arrow_scale
            if size <= 0.0:
                continue
            qx, qy, qz, qw = _arrow_quat(nx, ny, nz)
            head = min(0.3 * size, MAX_HEAD_LENGTH)
            arrows.append(
                ArrowPrimitive(
                    pose=Pose(position=point, orientation=Quaternion(x=qx, y=qy, z=qz, w=qw)),
                    shaft_length=size - head,
                    shaft_diameter=SHAFT_DIAMETER,
                    head_length=head,
                    head_diameter=HEAD_DIAMETER,
                    color=_ARROW_COLOR,
                )
            )
    stamp = Timestamp(sec=t_ns // 1_000_000_000, nsec=t_ns % 1_000_000_000)
    entity = SceneEntity(
        timestamp=stamp, frame_id=frame_id, id=CONTACT_ENTITY_ID, arrows=arrows, spheres=spheres
    )
    return SceneUpdate(entities=[entity]).encode()
