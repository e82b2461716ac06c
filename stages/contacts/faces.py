"""Flat opposing faces of an object: the axes a grasp closes along on a box-like object.

On a flat box the grasp axis must be a face normal: thumb and finger pads then lie on two
opposing faces. :func:`flat_axes` finds the horizontal bounding-box axes whose two faces are
flat and vertical and whose width fits the hand's aperture; the grasp sampler
(:mod:`stages.contacts.grasp`) closes along them, and along any fitting azimuth otherwise.
"""

from __future__ import annotations

import numpy as np

from stages.sim.surface import ObjectSurface

__all__ = ["flat_axes"]

_APERTURE = 0.10  # [m] widest face-to-face width the thumb and fingers close around
_FLAT = 0.97  # |n . a| of the face probes for a flat face
_OUT = 0.02  # [m] probe distance outside a face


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
