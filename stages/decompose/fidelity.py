"""Collision fidelity: how far an object's collision surface lies from its scan's surface.

The *collision surface* is the outer surface of the union of the convex hulls: the hulls' faces
less what lies inside or on another hull (within ``ON_TOLERANCE``), so the cut faces between
pieces, which CoACD leaves coplanar, are excluded. Distances are measured both ways, in [mm],
between surface samples (area-weighted, fixed seed) and the other surface:

* ``extra`` (collision -> scan): each exposed hull-surface sample's exact distance to the scan
  surface (closest point on its triangles). Geometry that is not there: a hull capping a
  bowl's cavity puts its cap far from every scan point, and so does a hull bulging over a
  concave region.
* ``missing`` (scan -> collision): each scan sample's distance to the collision surface: exact
  for a sample outside every hull (the nearest hull face); for one inside, its depth in the
  hull it is deepest in (a lower bound, exact where the nearest exposed face is that hull's).
  Geometry that cannot be touched: the inside of a capped cavity lies under the cap, a thin
  part no hull covers lies outside every hull.

A capped cavity scores its depth in the extra direction (the lid over a 53 mm bowl: ~49 mm);
in the missing direction it scores only what lies deeper than the nearest exposed surface: for
a thin wall the outer wall under the inner one (a wall thickness), for a thick solid with a
capped hole the hole's depth. The reported p50/p95/max (``Fidelity.p50`` etc.) are each the
worse of the two directions, so both kinds of error count; both directions are kept in
props.json ("extra_mm", "missing_mm").
"""

from __future__ import annotations

from typing import NamedTuple

import manifold3d as m3d
import numpy as np
import trimesh

from .procedural import TriMesh

__all__ = [
    "ON_TOLERANCE",
    "SAMPLES",
    "Distances",
    "Fidelity",
    "ScanSurface",
    "exposed_samples",
    "hull_planes",
    "measure_fidelity",
    "union_distance",
]

#: Surface samples per direction (exact distances: ~0.5 CPU-s per 10k on a 16k-face scan;
#: ~1.3 mm apart on a 159 mm bowl).
SAMPLES = 10_000

#: A hull-surface point within this distance [m] of another hull counts as covered by it (cut
#: faces, and slits between hulls no fingertip fits in).
ON_TOLERANCE = 1e-4


class Distances(NamedTuple):
    """Percentiles of one direction's distances [mm]."""

    p50: float
    p95: float
    max: float

    @classmethod
    def of(cls, d: np.ndarray) -> Distances:
        if len(d) == 0:
            return cls(0.0, 0.0, 0.0)
        p50, p95 = np.percentile(d, [50, 95])
        return cls(*(round(float(x) * 1e3, 4) for x in (p50, p95, d.max())))


class Fidelity(NamedTuple):
    """Collision-surface distances of a hull set to a scan (module docstring)."""

    extra: Distances  # collision surface -> scan
    missing: Distances  # scan -> collision surface
    #: per hull, the largest distance [m] of a sample it is to blame for: its own
    #: collision-surface samples (extra) and the scan samples it covers or is nearest (missing)
    hull_error: np.ndarray

    @property
    def p50(self) -> float:
        return max(self.extra.p50, self.missing.p50)

    @property
    def p95(self) -> float:
        return max(self.extra.p95, self.missing.p95)

    @property
    def max(self) -> float:
        return max(self.extra.max, self.missing.max)

    def within(self, p95: float, max_: float) -> bool:
        """Whether both directions' p95 and max [mm] are within the bounds."""
        return self.p95 <= p95 and self.max <= max_

    def as_dict(self) -> dict:
        return {
            "p50_mm": self.p50,
            "p95_mm": self.p95,
            "max_mm": self.max,
            "extra_mm": self.extra._asdict(),
            "missing_mm": self.missing._asdict(),
        }


def hull_planes(hull: TriMesh) -> np.ndarray:
    """(F, 4) outward face planes (n, -n.v) of a convex hull: signed distance = P @ [x, 1]."""
    tm = trimesh.Trimesh(hull.vertices, hull.faces, process=False)
    normals = np.asarray(tm.face_normals)
    offsets = -np.einsum("ij,ij->i", normals, hull.vertices[hull.faces[:, 0]])
    return np.concatenate([normals, offsets[:, None]], axis=1)


def _signed(planes: list[np.ndarray], pts: np.ndarray) -> np.ndarray:
    """(P, H) signed distance lower bound of each point to each convex hull (< 0 inside)."""
    homo = np.concatenate([pts, np.ones((len(pts), 1))], axis=1)
    return np.stack([(homo @ p.T).max(axis=1) for p in planes], axis=1)


class ScanSurface:
    """A scan prepared for repeated measures: its trimesh (whose proximity tree is built on the
    first query and then kept) and its surface samples per (count, seed). Measuring against it
    gives the same numbers as against the TriMesh; the adaptive budget measures one scan
    several times."""

    def __init__(self, scan: TriMesh):
        self.scan = scan
        self.mesh = trimesh.Trimesh(scan.vertices, scan.faces, process=False)
        self._samples: dict[tuple[int, int], np.ndarray] = {}

    def samples(self, count: int, seed: int) -> np.ndarray:
        key = (count, seed)
        if key not in self._samples:
            self._samples[key] = _sample(self.scan, count, seed)
        return self._samples[key]

    def distance(self, pts: np.ndarray) -> np.ndarray:
        _, d, _ = trimesh.proximity.closest_point(self.mesh, pts)
        return np.asarray(d, np.float64)


def _sample(mesh: TriMesh, count: int, seed: int) -> np.ndarray:
    tm = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
    pts, _ = trimesh.sample.sample_surface(tm, count, seed=seed)
    return np.asarray(pts, np.float64)


def _soup(hulls: list[TriMesh]) -> tuple[trimesh.Trimesh, np.ndarray]:
    """All hulls' triangles in one mesh, and each triangle's hull index."""
    tm = trimesh.util.concatenate(
        [trimesh.Trimesh(h.vertices, h.faces, process=False) for h in hulls]
    )
    return tm, np.repeat(np.arange(len(hulls)), [len(h.faces) for h in hulls])


def exposed_samples(
    hulls: list[TriMesh], samples: int = SAMPLES, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Samples of the collision surface: (P, 3) points and the hull each lies on.

    ``samples`` points are drawn on all hull faces by area; those inside or within
    ON_TOLERANCE of another hull are dropped.
    """
    soup, owner_of = _soup(hulls)
    pts, tri = trimesh.sample.sample_surface(soup, samples, seed=seed)
    pts, owner = np.asarray(pts, np.float64), owner_of[tri]
    sd = _signed([hull_planes(h) for h in hulls], pts)
    sd[np.arange(len(pts)), owner] = np.inf
    keep = sd.min(axis=1) > ON_TOLERANCE
    return pts[keep], owner[keep]


def measure_fidelity(
    scan: TriMesh | ScanSurface, hulls: list[TriMesh], samples: int = SAMPLES, seed: int = 0
) -> Fidelity:
    """Distances between the hulls' collision surface and the scan, both ways (module doc).

    Args:
        scan: the object's surface in [m] (open scans are fine), or a ScanSurface of it (same
            result, cheaper when one scan is measured repeatedly).
        hulls: convex hulls in the same frame, each non-degenerate and outward wound.
        samples: surface samples per direction.
        seed: sampling seed.

    Raises:
        ValueError: no hulls.
    """
    if not hulls:
        raise ValueError("measure_fidelity needs at least one hull")
    surface = scan if isinstance(scan, ScanSurface) else ScanSurface(scan)
    planes = [hull_planes(h) for h in hulls]
    on_c, owner = exposed_samples(hulls, samples, seed)
    extra = surface.distance(on_c)
    on_s = surface.samples(samples, seed + 1)
    sd = _signed(planes, on_s)  # (S, H)
    deepest = sd.argmin(axis=1)
    missing = -sd[np.arange(len(on_s)), deepest]  # depth inside, where inside some hull
    outside = missing < 0
    soup, owner_of = _soup(hulls)
    if outside.any():
        _, d, tri = trimesh.proximity.closest_point(soup, on_s[outside])
        missing[outside] = d
        deepest[outside] = owner_of[tri]
    hull_error = np.zeros(len(hulls))
    np.maximum.at(hull_error, owner, extra)
    np.maximum.at(hull_error, deepest, missing)
    return Fidelity(Distances.of(extra), Distances.of(missing), hull_error)


def union_distance(
    scan: TriMesh | ScanSurface, hulls: list[TriMesh], samples: int = SAMPLES, seed: int = 0
) -> np.ndarray:
    """Each scan sample's (measure_fidelity's missing-direction samples) exact distance [m] to
    the surface of the union of the hulls (manifold3d), inside or outside it.

    measure_fidelity's missing distance of a sample inside a hull is its depth in the one
    hull it is deepest in: where two hulls meet across a pit (a cut face through it) that
    reads the distance to the cut face, not to the collision surface over the pit.
    """
    surface = scan if isinstance(scan, ScanSurface) else ScanSurface(scan)
    solids = [m3d.Manifold.hull_points(np.asarray(h.vertices, np.float64)) for h in hulls]
    union = m3d.Manifold.batch_boolean(solids, m3d.OpType.Add).to_mesh()
    tm = trimesh.Trimesh(
        np.asarray(union.vert_properties)[:, :3], np.asarray(union.tri_verts), process=False
    )
    _, d, _ = trimesh.proximity.closest_point(tm, surface.samples(samples, seed + 1))
    return np.asarray(d, np.float64)
