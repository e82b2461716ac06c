"""Grasp mode: a neutral hand fitted around a grasp site, then closed until its fingers touch.

A retention grasp of this hand (what the held_states stage lifts) is a top-side grasp: the
palm above the object, the fingers curling down onto its far side, the thumb on the near side
pressing back toward them. Why the earlier "thumb-finger midpoint inside the object" sampler
did not hold in the lift (issue 4): most of its grasps were thumb + one finger,
often on a sphere's shoulder (normals 20-40 deg up: the squeeze pushes the object down and out),
with the IK free to put the wrist low, so the fingers' proximal links went through the object.

Per sample (:mod:`stages.contacts.sampling`) the recipe of the held_states stage's IK seed
grasps, generalised by geometry:

1. A *grasp site* from the object's geometry (:func:`grasp_site`): the thumb direction ``a``
   (horizontal) and the grasp centre. Across grasps: ``a`` along a flat-face axis
   (:func:`stages.contacts.faces.flat_axes`) or, for a non-flat object, a random azimuth along
   which the object fits the hand's aperture and is not much wider than at its narrowest (a
   stick is grasped across, not along); the centre on the object's vertical axis, in the upper
   part of the object, where both walls are squeezable (:func:`squeezable`). Rim grasps, for an
   object too wide for the hand (a bowl): the thumb inside a thin wall near the top, the
   fingers outside, ``a`` pointing inward. A site narrower than :data:`PINCH_WIDTH` is a pinch
   (thumb, index and middle finger) on the object's upper shoulders (:data:`PINCH_ELEVATION`):
   the index and middle finger side by side along the object, straddling the thumb.
2. Where the pads go (:func:`site_targets`): the fingers on the ``-a`` side, fanned around a
   round object :data:`PITCH` apart or side by side on a flat face (:data:`FLAT_PITCH`), the
   thumb on the ``+a`` side opposite their centre. The neutral hand is fitted onto those
   points (:func:`fit_pose`, palm facing down, tilted about ``a`` at random), then the IK puts
   every placed pad a few mm (:data:`STANDOFFS`) off its point, facing the surface.
3. Every placed finger closes from there along its own curl (:func:`closed_pose`) until it
   first touches the object, the table or another finger
   (:meth:`stages.contacts.acceptance.Acceptor.first_touch`). The thumb and the fingers whose
   pads touched first, on a squeezable wall and inside the pad region
   (:meth:`stages.contacts.acceptance.Acceptor.on_pad`), make the grasp; a placed finger that
   did not goes back to its fitted pose (clear of the object: the held_states stage wraps it
   on) or opens. Start poses are redrawn until the thumb and at least one finger touch so.
   A pinch does not close: the IK puts its pads :data:`PINCH_STANDOFF` off the surface (a curl
   from further out drives a fingertip's end into the table beside a thin object), and it
   needs :data:`PINCH_FINGERS` fingers; a pinch that never gets them is no grasp. Neither
   does a grasp of a flat face: the IK puts the pads :data:`FLAT_STANDOFF` off it (a finger
   curling onto a flat face touches it with its pad's tip edge, outside the tactile grid).
4. Targets: the closed pads themselves (the alignment points where they face), so the IK
   keeps the closed configuration; acceptance then checks it like any other.
"""

from __future__ import annotations

import weakref

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from stages.sim.grasp_sites import (
    FLAT_PITCH,
    PINCH_STANDOFF,
    PITCH,
    STANDOFF,
    GraspSite,
    fit_pose,
    site_targets,
)
from stages.sim.grasp_sites import PROBE_OUT as _OUT
from stages.sim.surface import ObjectSurface

__all__ = [
    "APERTURE",
    "CLOSE_GAIN",
    "FLAT_PITCH",
    "FLAT_STANDOFF",
    "PINCH_ELEVATION",
    "PINCH_FINGERS",
    "PINCH_STANDOFF",
    "PINCH_UP",
    "PINCH_WIDTH",
    "PITCH",
    "STANDOFF",
    "STANDOFFS",
    "TWIST",
    "GraspSite",
    "closed_pose",
    "fit_pose",
    "grasp_site",
    "min_horizontal_width",
    "rim_sites",
    "site_targets",
    "squeezable",
]

APERTURE = 0.11  # [m] widest object the thumb and fingers close around
PINCH_ELEVATION = 0.35
"""Elevation [rad] of the pinch pads' normals on a thin object: on its upper shoulders, so the
fingertips stay above the table (pads facing sideways would need the space below the axis)."""
PINCH_FINGERS = 2
"""Fingers a pinch needs on the object besides the thumb: a thumb and one finger leave the
object free to pivot about the line through their contacts (point contacts carry no torsional
friction), so a lifted stick swings out; two fingers straddling the thumb hold it."""
FLAT_STANDOFF = 0.0015
"""Distance [m] off a flat face the IK puts the pads at (no curl closure follows: a finger
curling onto a flat face touches it with its pad's tip edge first)."""
PINCH_UP = 0.75
"""Largest upward normal component of a pinch pad's wall."""
PINCH_WIDTH = 0.035
"""Width [m] across a grasp below which it is a pinch: thumb, index and middle finger (the
ring and little finger stay open), as the thumb cannot close its pad onto four fingers' pads
across a thin stick."""
_NARROW = 0.5  # across grasps: width at most narrowest + this fraction of the spare aperture
_WALL_NZ = 0.35  # largest -n_z of a squeezable wall (the pads lift from below)
_WALL_UP = 0.15  # largest n_z: above the widest section a squeeze pushes the object out down
_TABLE_CLEAR = 0.013  # [m] lowest target height above the object's base (at most half height)
_TOP_CLEAR = 0.008  # [m] below the top (at most a quarter of the height)
_REACH = 0.03  # [m] deepest grasp centre below the top clearance (the palm stays above)
_RIM_DROP = (0.006, 0.014)  # [m] rim grasp height below the top
_MAX_WALL = 0.03  # [m] thickest wall a rim grasp pinches
_TRIES = 32
STANDOFFS = (STANDOFF, 0.003)
"""Fit distances [m] tried in turn by a sample's redraws: from 6 mm a finger closing on a
vertical wall rolls onto its tip's edge, from 3 mm a pad tilted by the fit can sit too deep."""
CLOSE_GAIN = 2.2
"""The closure path runs from the open pose through neutral to ``open + CLOSE_GAIN * (neutral -
open)`` (clipped to the joint limits): each finger's own curl, the thumb's opposition."""
TWIST = 0.15
"""Std [rad] of a random tilt of the fitted hand about the grasp axis."""


def _horizontal(psi: float) -> np.ndarray:
    return np.array([np.cos(psi), np.sin(psi), 0.0])


def _width(surface: ObjectSurface, a: np.ndarray) -> float:
    return surface.support(a) + surface.support(-a)


def _band(lo: np.ndarray, hi: np.ndarray) -> tuple[float, float]:
    """Heights a grasp centre may take: the upper part of the object above the table."""
    height = hi[2] - lo[2]
    z_lo = lo[2] + min(_TABLE_CLEAR, 0.5 * height)
    z_hi = hi[2] - min(_TOP_CLEAR, 0.25 * height)
    return max(z_lo, z_hi - _REACH), z_hi


_SAMPLED_WIDTHS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _sampled_widths(surface: ObjectSurface) -> np.ndarray:
    """Widths across 13 azimuths in [0, pi] (computed once per surface).  # (13,)"""
    if surface not in _SAMPLED_WIDTHS:
        widths = np.array([_width(surface, _horizontal(p)) for p in np.linspace(0, np.pi, 13)])
        widths.flags.writeable = False
        _SAMPLED_WIDTHS[surface] = widths
    return _SAMPLED_WIDTHS[surface]


def _across_limit(surface: ObjectSurface) -> float:
    """Widest across site drawn on a non-flat object [m]."""
    widths = _sampled_widths(surface)
    return min(APERTURE, widths.min() + _NARROW * (APERTURE - widths.min()))


def _across(surface, rng, axes) -> GraspSite | None:
    lo, hi = surface.bbox
    centre = (lo + hi) / 2
    if axes:
        axis, sign = axes[rng.integers(len(axes))]
        a = sign * np.eye(3)[axis]
    else:
        limit = _across_limit(surface)
        a = _horizontal(rng.uniform(0.0, 2 * np.pi))
        if _width(surface, a) > limit:
            return None
    z_lo, z_hi = _band(lo, hi)
    centre[2] = rng.uniform(z_lo, z_hi) if z_hi > z_lo else (lo[2] + hi[2]) / 2
    d_t, d_f = surface.support(a), surface.support(-a)
    near = surface.nearest(np.stack([centre + a * (d_t + _OUT), centre - a * (d_f + _OUT)]))
    if not squeezable(near.normal).all():
        return None
    return GraspSite(a, centre, d_t, d_f, bool(axes), False)


def _rim(surface, rng) -> GraspSite | None:
    lo, hi = surface.bbox
    centre = (lo + hi) / 2
    r = _horizontal(rng.uniform(0.0, 2 * np.pi))
    z = hi[2] - rng.uniform(*_RIM_DROP)
    reach = surface.support(r)
    axis = np.array([centre[0], centre[1], z])
    probes = np.stack([axis + r * (reach + _OUT), axis + r * (reach - _MAX_WALL)])
    near = surface.nearest(probes)
    inner_ok = near.distance[1] > 0 and near.normal[1] @ r < -0.5
    if not inner_ok or near.normal[0] @ r < 0.5:
        return None
    p_out, p_in = near.point
    wall = float((p_out - p_in) @ r)
    if not 0.0 < wall < _MAX_WALL:
        return None
    mid = 0.5 * (p_out + p_in)
    mid[2] = z
    return GraspSite(-r, mid, 0.5 * wall, 0.5 * wall, False, True)


def grasp_site(
    surface: ObjectSurface, rng: np.random.Generator, axes: list[tuple[int, float]]
) -> GraspSite:
    """Draw a grasp site (see the module docstring, step 1).

    Args:
        surface: the object's surface queries.
        rng: the sample's generator.
        axes: flat-face axes of the object (:func:`stages.contacts.faces.flat_axes`).

    Returns:
        The site; after ``_TRIES`` failed draws the last across site regardless of its walls.
    """
    lo, hi = surface.bbox
    too_wide = rim_sites(surface, axes)
    for _ in range(_TRIES):
        site = _rim(surface, rng) if too_wide else _across(surface, rng, axes)
        if site is not None:
            return site
    a = _horizontal(rng.uniform(0.0, 2 * np.pi))
    centre = (lo + hi) / 2
    return GraspSite(a, centre, surface.support(a), surface.support(-a), False, False)


def rim_sites(surface: ObjectSurface, axes: list[tuple[int, float]]) -> bool:
    """Whether :func:`grasp_site` draws rim sites on this object (too wide for the hand at
    every sampled azimuth and no flat-face axes); otherwise it draws across sites."""
    return not axes and _sampled_widths(surface).min() > APERTURE


def min_horizontal_width(surface: ObjectSurface) -> float:
    """Smallest width of the object across any horizontal direction [m] (a lower bound of
    ``support(a) + support(-a)`` for every horizontal unit ``a``).

    The widths are those of the hull vertices projected onto the table plane; the smallest
    width of a convex polygon is taken across one of its edges (rotating calipers), so the
    minimum over the 2-D hull's edge normals is exact. 0 for a degenerate (flat) projection.
    """
    xy = np.asarray(surface.vertices[:, :2], dtype=np.float64)
    try:
        hull = ConvexHull(xy)
    except (QhullError, ValueError):
        return 0.0
    normals = hull.equations[:, :2]  # unit edge normals
    proj = xy[hull.vertices] @ normals.T  # (V, E)
    return float((proj.max(axis=0) - proj.min(axis=0)).min())


def squeezable(normal: np.ndarray, up: float = _WALL_UP) -> np.ndarray:
    """Whether outward normals belong to walls a grasp can squeeze.  # (N,) from (N, 3)

    Args:
        normal: outward normals.  # (N, 3)
        up: largest upward component (a pinch of a thin object takes its shoulders:
            :data:`PINCH_UP`).
    """
    nz = np.asarray(normal)[..., 2]
    return (nz >= -_WALL_NZ) & (nz <= up)


def closed_pose(spec, limits: np.ndarray) -> np.ndarray:
    """End of the closure path (see :data:`CLOSE_GAIN`), spec.finger_joints order [rad].

    Args:
        spec: the hand spec.
        limits: finger joint ranges, spec.finger_joints order.  # (J, 2)
    """
    open_q, neutral = spec.pose_vector("open"), spec.pose_vector("neutral")
    return np.clip(open_q + CLOSE_GAIN * (neutral - open_q), limits[:, 0], limits[:, 1])
