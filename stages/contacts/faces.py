"""Grasp mode on flat faces: thumb and finger pads on two opposing faces of the object.

The thumb-finger midpoint placed inside the object (:mod:`stages.contacts.sampling`) suits
round objects; on a flat box it drops pads on edges and neighbouring pads onto each other. For an
object with a pair of flat, opposing vertical faces (normals ``+a`` and ``-a`` along a horizontal
bounding-box axis narrower than the hand's aperture) a grasp sample instead:

1. picks the axis ``a`` (and its sign) and a grasp height ``h`` above the table clearance;
2. approaches from a direction ``u`` perpendicular to ``a`` (from above, :data:`ELEVATION`),
   the palm facing ``-u`` and the fingers pointing along ``-a``, so they curl onto the ``-a``
   face while the thumb opposes on the ``+a`` face; the thumb-finger midpoint is put on the
   grasp axis at height ``h`` (near the top); fingers that do not touch are opened;
3. puts the thumb target on the ``+a`` face and ``k`` finger targets on the ``-a`` face, spread
   along the face (the fingers' own order across the hand, at least ``_SPACING`` apart so
   neighbouring pads do not touch), each the surface point seen from outside the face.
"""

from __future__ import annotations

import numpy as np

from stages.contacts.surface import ObjectSurface

__all__ = ["ELEVATION", "face_start", "face_targets", "flat_axes"]

_APERTURE = 0.10  # [m] widest object the thumb and fingers close around
_FLAT = 0.97  # |n . a| of the face probes for a flat face
_SPACING = 0.025  # [m] between neighbouring finger targets (pads are 13 mm wide)
_TABLE_CLEAR = 0.013  # [m] lowest target height above the object's base
_TOP_CLEAR = 0.008  # [m] below the top edge
_EDGE = 0.008  # [m] from the side edges of a face
_OUT = 0.02  # [m] probe distance outside a face
_REACH = 0.03  # [m] deepest grasp height below the top clearance (the palm stays above)
ELEVATION = (np.radians(55.0), np.radians(90.0))
"""Approach elevation of face grasps: from above, so the fingers spread horizontally along the
face and the palm and little finger stay clear of the table."""


def flat_axes(surface: ObjectSurface) -> list[tuple[int, float]]:
    """Horizontal axes (0: x, 1: y) and signs with flat opposing faces that fit the hand."""
    lo, hi = surface.bbox
    centre = (lo + hi) / 2
    out = []
    for axis in (0, 1):
        width = hi[axis] - lo[axis]
        if width > _APERTURE:
            continue
        tang = 1 - axis
        a = np.eye(3)[axis]
        span = 0.3 * (hi[tang] - lo[tang])
        probes = []
        for sign in (1.0, -1.0):
            for off in (-span, 0.0, span):
                p = centre.copy()
                p[tang] += off
                p[axis] = centre[axis] + sign * (width / 2 + _OUT)
                probes.append(p)
        near = surface.nearest(np.array(probes))
        signs = np.repeat([1.0, -1.0], 3)
        if np.all(near.normal @ a * signs > _FLAT):
            out.extend([(axis, 1.0), (axis, -1.0)])
    return out


def face_start(surface: ObjectSurface, rng: np.random.Generator, axes, elevation):
    """Grasp axis ``a`` (unit, object frame), approach ``u``, grasp centre (object frame) and
    finger direction ``f = -a``."""
    lo, hi = surface.bbox
    axis, sign = axes[rng.integers(len(axes))]
    a = sign * np.eye(3)[axis]
    t = np.eye(3)[1 - axis] * rng.choice([-1.0, 1.0])
    el = rng.uniform(*elevation)
    u = np.cos(el) * t + np.sin(el) * np.array([0.0, 0.0, 1.0])
    z_lo, z_hi = lo[2] + _TABLE_CLEAR, hi[2] - _TOP_CLEAR
    h = rng.uniform(max(z_lo, z_hi - _REACH), z_hi) if z_hi > z_lo else (lo[2] + hi[2]) / 2
    centre = (lo + hi) / 2
    centre[2] = h
    return a, u, centre


def face_targets(
    surface: ObjectSurface,
    rng: np.random.Generator,
    a: np.ndarray,
    centre: np.ndarray,
    across: np.ndarray,
    finger_offsets: np.ndarray,
    k: int,
    sigma: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Targets of the thumb and ``k`` fingers on the faces ``+a`` / ``-a`` (object frame).

    Args:
        surface: the object's surface queries.
        rng: the sample's generator.
        a: grasp axis, thumb side.  # (3,)
        centre: grasp centre on the axis [m].  # (3,)
        across: unit direction across the fingers in the face plane.  # (3,)
        finger_offsets: each non-thumb finger's pad position along ``across`` [m].  # (F-1,)
        k: fingers to place (1..F-1).
        sigma: std of the tangential target noise [m].

    Returns:
        Contact flags (F,), targets (F, 3) [m] and outward normals (F, 3); the thumb is last.
    """
    lo, hi = surface.bbox
    n_f = len(finger_offsets) + 1
    half = 0.5 * float(np.abs(hi - lo) @ np.abs(a))
    # k neighbouring fingers (a random contiguous run) in their order across the hand, noisy,
    # then pushed apart to at least _SPACING; fingers that no longer fit on the face are dropped
    extent = 0.5 * float(np.abs(hi - lo) @ np.abs(across)) - _EDGE
    first = rng.integers(0, n_f - 1 - k + 1)
    chosen = np.arange(first, first + k)
    off = finger_offsets[chosen] + rng.normal(0.0, sigma, size=k)
    order = np.argsort(off, kind="stable")
    chosen, off = chosen[order], off[order]
    for j in range(1, k):
        off[j] = max(off[j], off[j - 1] + _SPACING)
    while len(off) > 1 and off[-1] - off[0] > 2 * extent:
        keep = slice(1, None) if rng.random() < 0.5 else slice(None, -1)
        chosen, off = chosen[keep], off[keep]
    off = off - (off[0] + off[-1]) / 2
    room = max(extent - (off[-1] - off[0]) / 2, 0.0)
    off = off + rng.uniform(-room, room)
    probes = np.zeros((n_f, 3))
    probes[-1] = centre + a * (half + _OUT) + across * rng.normal(0.0, sigma)
    for j, i in enumerate(chosen):
        probes[i] = centre - a * (half + _OUT) + across * off[j]
    probes[:, 2] += rng.normal(0.0, sigma, size=n_f)
    if hi[2] - _TOP_CLEAR > lo[2] + _TABLE_CLEAR:  # noise must not put a pad at the table
        probes[:, 2] = np.clip(probes[:, 2], lo[2] + _TABLE_CLEAR, hi[2] - _TOP_CLEAR)
    near = surface.nearest(probes)
    contact = np.zeros(n_f, dtype=bool)
    contact[chosen] = True
    contact[-1] = True
    return contact, near.point, near.normal
