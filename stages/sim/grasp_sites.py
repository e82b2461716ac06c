"""Grasp sites on an object's surface: where a hand's pads go, and the hand fitted onto them.

Shared by the contacts stage's grasp sampler (:mod:`stages.contacts.grasp`, which finds the
sites and closes the fingers) and the relocation task's pinch fits
(:mod:`stages.relocation.pinch`, which refits the same recipe to a placement):

- :class:`GraspSite`: the thumb direction ``a`` and the grasp centre of a site (object frame);
- :func:`site_targets`: where the pads of a neutral hand go on a site (fingers on the ``-a``
  side, fanned :data:`PITCH` apart or side by side :data:`FLAT_PITCH` apart, the thumb opposite);
- :func:`fit_pose`: the rigid wrist pose that best maps the hand's pads onto such targets with
  the palm facing down.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from stages.sim.surface import ObjectSurface

__all__ = [
    "FLAT_PITCH",
    "PINCH_STANDOFF",
    "PITCH",
    "PROBE_OUT",
    "STANDOFF",
    "GraspSite",
    "fit_pose",
    "site_targets",
]

PITCH = 0.026
"""Arc spacing [m] of the fingers' pads fanned around a round object (13 mm wide pads)."""
FLAT_PITCH = 0.02
"""Spacing [m] of the fingers' pads side by side on a flat face or along a stick."""
PINCH_STANDOFF = 0.003
"""Distance [m] off the surface the IK puts a pinch's pads at (no curl closure follows)."""
STANDOFF = 0.006
"""Distance [m] of the fitted pads outside the surface (the fingers then close)."""
PROBE_OUT = 0.005
"""Probe distance [m] outside the surface (rays start this far out)."""
_UP_ARM = 0.05  # [m] lever of the virtual points that keep the palm facing down
_MARCH_STEPS = 16
_MARCH_TOL = 5e-4  # [m] a ray ends this close to the surface
_MARCH_BACK = 2e-3  # [m] the surface point is queried from this far back along the ray
_FAN_MAX = 1.2  # [rad] widest azimuth of a finger from -a on a round object
_RAY_MARGIN = 0.03  # [m] radial rays start this far outside the deeper wall


class GraspSite(NamedTuple):
    """Where a grasp closes (object frame).

    Attributes:
        a: thumb direction, horizontal unit vector (fingers on the ``-a`` side).  # (3,)
        centre: grasp centre, between thumb and finger surfaces [m].  # (3,)
        thumb_depth: distance of the thumb-side surface from the centre along ``a`` [m].
        finger_depth: distance of the finger-side surface from the centre along ``-a`` [m].
        flat: whether the finger side is a flat face (targets must fit on it).
        rim: whether this is a rim grasp (thumb inside a wall).
    """

    a: np.ndarray
    centre: np.ndarray
    thumb_depth: float
    finger_depth: float
    flat: bool
    rim: bool


def _march(surface: ObjectSurface, start: np.ndarray, direction: np.ndarray, depth: np.ndarray):
    """First surface points along rays (sphere tracing on the hulls' distance), queried just
    outside (on the surface the normal is vague); the nearest point where a ray misses.

    A ray that has stopped stays where it is, so it would get the same answer again: only the
    rays still going are queried (the same ``t`` as querying every ray every step)."""
    t = np.zeros(len(start))
    live = np.ones(len(start), dtype=bool)
    for _ in range(_MARCH_STEPS):
        idx = np.flatnonzero(live)
        near = surface.nearest(start[idx] + t[idx, None] * direction[idx])
        go = (near.distance > _MARCH_TOL) & (t[idx] < depth[idx])
        live[idx] = go
        if not go.any():
            break
        t[idx] = np.where(
            go, np.minimum(t[idx] + np.maximum(near.distance, 0.0), depth[idx]), t[idx]
        )
    near = surface.nearest(start + np.maximum(t - _MARCH_BACK, 0.0)[:, None] * direction)
    return near.point, near.normal


def site_targets(
    surface: ObjectSurface,
    site: GraspSite,
    across: np.ndarray,
    offsets: np.ndarray,
    placed: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Where the pads of a neutral hand go on a grasp site (object frame).

    The fingers at their lateral ``offsets`` (centred on the placed fingers), the thumb on the
    ``+a`` side opposite their centroid; each the first surface point along a ray toward the
    site's axis at the site's height, or the nearest surface point where the ray misses. On a
    flat site (or for a pinch) the rays are parallel, the fingers side by side on the ``-a``
    face :data:`FLAT_PITCH` apart; otherwise they are radial, the fingers fanned around the
    object :data:`PITCH` apart along its surface, as a hand wraps a ball or a can.

    Args:
        surface: the object's surface queries.
        site: the grasp site.
        across: unit horizontal direction across the fingers.  # (3,)
        offsets: the fingers' pad positions along ``across`` [m] (thumb excluded).  # (F-1,)
        placed: which fingers (thumb excluded) are placed; all if None.  # (F-1,)

    Returns:
        Points (F, 3) [m] and outward normals (F, 3), the thumb last.
    """
    n_f = len(offsets) + 1
    placed = np.ones(n_f - 1, dtype=bool) if placed is None else np.asarray(placed, dtype=bool)
    lateral = np.zeros(n_f)
    parallel = site.flat or site.rim or not placed.all()  # a pinch: side by side along a stick
    # evenly spread at a pitch, in the fingers' own order across the hand (a neutral hand's
    # ring and little finger nearly touch: the IK spreads them)
    rank = np.argsort(np.argsort(-offsets[placed]))
    lateral[:-1][placed] = (FLAT_PITCH if parallel else PITCH) * ((placed.sum() - 1) / 2 - rank)
    if parallel:
        starts = site.centre + np.outer(lateral, across)
        depth = np.full(n_f, site.finger_depth + PROBE_OUT)
        depth[-1] = site.thumb_depth + PROBE_OUT
        side = np.where(np.arange(n_f) == n_f - 1, 1.0, -1.0)  # thumb on +a, fingers on -a
        return _march(
            surface, starts + np.outer(side * depth, site.a), -np.outer(side, site.a), depth
        )
    radius = site.finger_depth + STANDOFF
    theta = np.clip(lateral / radius, -_FAN_MAX, _FAN_MAX)
    theta[-1] = np.pi + theta[:-1][placed].mean()  # the thumb opposite the fingers' centroid
    out = -np.outer(np.cos(theta), site.a) + np.outer(np.sin(theta), across)  # (F, 3)
    reach = np.full(n_f, max(site.finger_depth, site.thumb_depth) + _RAY_MARGIN)
    return _march(surface, site.centre + out * reach[:, None], -out, reach)


def fit_pose(local: np.ndarray, world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rigid transform that best maps hand-frame points onto world points (Kabsch), with the
    hand's z axis (the back of the hand) kept near the world's z (the palm faces down).

    Args:
        local: points in the wrist frame [m].  # (N, 3)
        world: their goals [m].  # (N, 3)

    Returns:
        Rotation (3, 3) and translation (3,) with ``R @ local + p ~= world``.
    """
    cl, cw = local.mean(axis=0), world.mean(axis=0)
    up = np.array([0.0, 0.0, _UP_ARM])  # the back of the hand up: pads alone are coplanar
    local = np.vstack([local, cl + up, cl - up])
    world = np.vstack([world, cw + up, cw - up])
    h = (local - cl).T @ (world - cw)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T))
    rot = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return rot, cw - rot @ cl
