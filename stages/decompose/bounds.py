"""How much volume ANY few convex pieces must add to a thin curved shell (an estimate).

A convex piece that covers a patch of a curved surface also fills the cap between the surface
and the plane through the patch's rim, on the concave side where there is no material. For a
small patch of area A on a surface of Gaussian curvature K > 0 the cap is smallest for an
elliptic patch bounded by a level set of the osculating paraboloid z = (k1 x^2 + k2 y^2) / 2:

    cap(A) = A^2 sqrt(K) / (4 pi)

(a tilted rim plane is the same paraboloid shifted, so no patch shape of that area does
better). Covering the surface with N patches of local density n(x) (integral of n dA = N), the
caps add at least the integral of sqrt(K) / (4 pi n) dA, smallest for n ~ K^(1/4):

    excess(N) >= (integral over K > 0 of K^(1/4) dA)^2 / (4 pi N)

Regions with K <= 0 (flat bottoms, saddle-shaped rims) are counted as free, so the estimate errs
low. It holds for thin shells, where the cap is not material; it is a small-patch (quadratic)
approximation, not a proof for large patches. Here it is evaluated for shells of revolution
about the vertical axis through the bounding-box centre (bowls, cups): the outer wall profile
r(z) is read off surface samples, smoothed, and its Gaussian curvature K = -r''(s) / r(s)
(s = arc length) integrated over the surface of revolution. The profile is the wall's inner
(concave) side, where the caps lie.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import trimesh
from scipy.signal import savgol_filter

from .procedural import TriMesh

__all__ = ["ShellBound", "revolution_profile", "shell_excess_bound"]


class ShellBound(NamedTuple):
    """Curvature estimate of the least volume N convex pieces add to a thin shell."""

    excess: float  # [m^3] least union-minus-solid volume of n_hulls covering pieces
    n_hulls: int
    curvature_integral: float  # integral over K > 0 of K^(1/4) dA [m^1.5]
    area: float  # [m^2] area of the profile's surface of revolution (one side of the wall)
    positive_fraction: float  # share of that area with K > 0

    def hulls_for(self, excess: float) -> int:
        """Fewest pieces whose estimated least excess is at most ``excess`` [m^3]."""
        if excess <= 0:
            raise ValueError(f"excess={excess} is invalid; valid: a volume > 0 [m^3]")
        return math.ceil(self.curvature_integral**2 / (4 * math.pi * excess))


def revolution_profile(
    mesh: TriMesh,
    centre: tuple[float, float] = (0.4, 0.8),
    samples: int = 200_000,
    bins: int = 200,
    seed: int = 0,
) -> np.ndarray:
    """Inner (concave-side) wall profile of a shell of revolution about the vertical axis
    through the bounding-box centre.

    Surface samples are taken to (r, z) (z from the lowest point) and binned by their angle
    around a point inside the concave side; per bin the 40 % of the points nearest that point
    (the wall's inner side) give the median (r, z).

    Args:
        mesh: closed or open surface in [m], z up.
        centre: (r, z) of the binning point as fractions of (largest r, height).
        samples: surface samples.
        bins: angular bins (profile points before resampling).
        seed: sampling seed.

    Returns:
        (P, 2) profile points (r, z) [m], ordered along the profile.
    """
    tm = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
    pts, _ = trimesh.sample.sample_surface(tm, samples, seed=seed)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    mid = (lo + hi) / 2
    r = np.hypot(pts[:, 0] - mid[0], pts[:, 1] - mid[1])
    z = pts[:, 2] - lo[2]
    cr, cz = centre[0] * r.max(), centre[1] * z.max()
    angle = np.arctan2(z - cz, r - cr)
    dist = np.hypot(r - cr, z - cz)
    edges = np.linspace(angle.min(), angle.max(), bins + 1)
    which = np.clip(np.searchsorted(edges, angle, side="right") - 1, 0, bins - 1)
    profile = []
    for b in range(bins):
        sel = which == b
        if sel.sum() < 8:
            continue
        inner = sel & (dist <= np.percentile(dist[sel], 40))
        profile.append((np.median(r[inner]), np.median(z[inner])))
    return np.array(profile)  # (P, 2)


def shell_excess_bound(
    mesh: TriMesh, n_hulls: int, smooth: float = 0.08, resample: int = 400, **profile_kw
) -> ShellBound:
    """Estimates the least volume ``n_hulls`` convex pieces covering a shell add (module doc).

    Args:
        mesh: thin shell of revolution about the vertical axis, in [m], z up.
        n_hulls: number of convex pieces (>= 1).
        smooth: Savitzky-Golay window as a fraction of the resampled profile (scan noise).
        resample: profile points after arc-length resampling.
        **profile_kw: passed to revolution_profile.

    Raises:
        ValueError: n_hulls < 1 or smooth outside (0, 0.5].
    """
    if n_hulls < 1:
        raise ValueError(f"n_hulls={n_hulls} is invalid; valid: an integer >= 1")
    if not 0 < smooth <= 0.5:
        raise ValueError(f"smooth={smooth} is invalid; valid: a fraction in (0, 0.5]")
    prof = revolution_profile(mesh, **profile_kw)
    seg = np.hypot(*np.diff(prof, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    grid = np.linspace(0.0, s[-1], resample)
    window = max(5, int(smooth * resample) | 1)
    r = savgol_filter(np.interp(grid, s, prof[:, 0]), window, 3)
    z = savgol_filter(np.interp(grid, s, prof[:, 1]), window, 3)
    ds = grid[1] - grid[0]
    r1, z1 = np.gradient(r, ds), np.gradient(z, ds)
    r2, z2 = np.gradient(r1, ds), np.gradient(z1, ds)
    speed = np.hypot(r1, z1)
    k_meridian = (r1 * z2 - z1 * r2) / speed**3
    k_hoop = z1 / (speed * np.maximum(r, 1e-6))
    gauss = k_meridian * k_hoop
    d_area = 2 * np.pi * np.maximum(r, 0.0) * speed * ds
    pos = gauss > 0
    integral = float(np.sum(gauss[pos] ** 0.25 * d_area[pos]))
    area = float(d_area.sum())
    return ShellBound(
        integral**2 / (4 * math.pi * n_hulls),
        n_hulls,
        integral,
        area,
        float(d_area[pos].sum() / area) if area > 0 else 0.0,
    )
