"""Nearest points and outward normals on an object's convex collision hulls, via MuJoCo.

The object MJCF of a decompose artifact is loaded on its own with one extra probe: a tiny sphere
geom. A query writes the probe's position and asks ``mj_geomDistance`` (GJK on the convex hull
meshes) for the nearest point of every hull; the closest one wins. For a point outside the object
that is the exact nearest point of the union of hulls. All coordinates are in the object frame
(the object body at the origin with identity orientation, as in the Parquet columns).
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import mujoco
import numpy as np

from stages.sim.object_mjcf import SceneError, load_object_spec

__all__ = [
    "PRUNE_MARGIN",
    "ObjectSurface",
    "SurfaceError",
    "SurfacePoint",
    "nearest_hulls",
    "object_points",
]

_PROBE_RADIUS = 1e-5  # [m]
_NORMAL_EPS = 1e-7  # [m]
PRUNE_MARGIN = 1e-4
"""Slack [m] of the hull pruning (:func:`nearest_hulls`) over the distance queries' accuracy."""


class SurfaceError(ValueError):
    """The object MJCF is missing, does not parse or has no colliding hull."""


class SurfacePoint(NamedTuple):
    """Nearest surface points of a batch of query points (object frame).

    Attributes:
        point: nearest point on the surface [m].  # (N, 3)
        normal: outward unit normal there (zero for a query beyond the search radius).  # (N, 3)
        distance: signed distance of the query to the surface [m] (negative inside).  # (N,)
    """

    point: np.ndarray
    normal: np.ndarray
    distance: np.ndarray


def nearest_hulls(m, d, hulls, geom, lower, distmax, fromto) -> np.ndarray:
    """The hulls, in their order, that can be the nearest to ``geom`` (or within ``distmax``
    of it): all but those whose bounding-sphere lower bound ``lower`` on the distance exceeds
    the distance of the hull with the smallest bound (by :data:`PRUNE_MARGIN`). A loop over
    these keeping the first strictly nearest hull, as over all hulls, picks the same hull with
    the same distance: a skipped hull is farther than that one, so it never was the first
    nearest. ``fromto`` is scratch.  # (K,) hull geom ids

    Args:
        m, d: the model and data (``d``'s geom poses set).
        hulls: candidate geom ids.  # (H,)
        geom: the other geom.
        lower: lower bounds of the distance of each hull to ``geom`` [m].  # (H,)
        distmax: the queries' search radius [m].
        fromto: scratch (6,).
    """
    if len(hulls) < 3:
        return hulls
    first = int(np.argmin(lower))
    bound = min(
        mujoco.mj_geomDistance(m, d, int(hulls[first]), int(geom), distmax, fromto), distmax
    )
    return hulls[lower <= bound + PRUNE_MARGIN]


def _object_spec(object_xml: Path) -> mujoco.MjSpec:
    try:
        return load_object_spec(object_xml)
    except SceneError as exc:
        raise SurfaceError(str(exc)) from None


class ObjectSurface:
    """Surface queries on one object's collision hulls.

    Args:
        object_xml: the object.xml of a decompose artifact (body ``object``).

    Attributes:
        vertices: hull vertices, object frame [m].  # (V, 3)
        com: the body's centre of mass, object frame [m].  # (3,)
        radius: largest distance of a hull vertex from ``com`` [m].

    Raises:
        SurfaceError: for a missing/invalid file or an object without colliding geoms.
    """

    def __init__(self, object_xml: Path | str):
        path = Path(object_xml)
        spec = _object_spec(path)
        body = spec.body("object")
        if body is None:
            raise SurfaceError(f"object MJCF {str(path)!r} has no body 'object'")
        for joint in list(body.joints):
            spec.delete(joint)
        probe = spec.worldbody.add_body(name="probe", mocap=True)
        probe.add_geom(name="probe", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[_PROBE_RADIUS, 0, 0])
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        mujoco.mj_kinematics(self.model, self.data)
        m = self.model
        bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "object")
        self.hulls = np.array(
            [
                g
                for g in np.flatnonzero(m.geom_bodyid == bid)
                if m.geom_contype[g] or m.geom_conaffinity[g]
            ],
            dtype=int,
        )
        if self.hulls.size == 0:
            raise SurfaceError(f"object MJCF {str(path)!r} has no colliding hull geom")
        self.probe = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "probe")
        verts = []
        for g in self.hulls:
            if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH:
                mid = m.geom_dataid[g]
                adr, n = m.mesh_vertadr[mid], m.mesh_vertnum[mid]
                rot = self.data.geom_xmat[g].reshape(3, 3)
                local = m.mesh_vert[adr : adr + n].astype(np.float64)
                verts.append(local @ rot.T + self.data.geom_xpos[g])
            else:
                c, h = m.geom_aabb[g, :3], m.geom_aabb[g, 3:]
                verts.append(self.data.geom_xpos[g] + c + np.array([-h, h]).reshape(2, 3))
        self.vertices = np.concatenate(verts)  # (V, 3) hull vertices, object frame
        self.vertices.flags.writeable = False  # bbox and support are computed once from them
        self._lo, self._hi = self.vertices.min(axis=0), self.vertices.max(axis=0)
        self._centred = self.vertices - (self._lo + self._hi) / 2
        self._fromto = np.zeros(6)
        self.prune = True  # False: every hull queried (the reference path, same result)
        self._hull_ids = self.hulls.tolist()
        # the hulls' bounding spheres (the object does not move; only the probe does)
        self._centres = self.data.geom_xpos[self.hulls].copy()
        self._radii = m.geom_rbound[self.hulls] + m.geom_rbound[self.probe]
        self.com = self.data.xipos[bid].copy()  # centre of mass, object frame
        self.com.flags.writeable = False
        self.radius = float(np.linalg.norm(self.vertices - self.com, axis=1).max())

    @property
    def bbox(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper corners of the hull vertices [m].  # (3,), (3,)"""
        return self._lo.copy(), self._hi.copy()

    def support(self, direction: np.ndarray) -> float:
        """Largest extent of the object along a unit direction from the bbox centre [m]."""
        return float((self._centred @ np.asarray(direction)).max())

    def nearest(self, points: np.ndarray, distmax: float = 1.0) -> SurfacePoint:
        """Nearest surface point, outward normal and signed distance of each query point.

        The per-point work is only the ``mj_geomDistance`` calls (the same calls, in the same
        order, as :meth:`nearest_serial`, the reference); the hulls' lower bounds, the normals
        and the step-out of on-surface queries are computed for all points at once, with the
        same floating-point operations per element, so the result is bit for bit the
        reference's (tests/stages/contacts/test_fast_queries.py).

        Args:
            points: query points in the object frame [m].  # (N, 3)
            distmax: search radius [m]; farther queries report ``distmax``.
        """
        if not self.prune:
            return self.nearest_serial(points, distmax)
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        n = len(points)
        out_p, out_d = np.zeros((n, 3)), np.full(n, np.inf)
        found = np.zeros(n, dtype=bool)
        m, d, ft = self.model, self.data, self._fromto
        probe, hulls = self.probe, self._hull_ids
        xpos = d.geom_xpos
        geom_distance = mujoco.mj_geomDistance
        prune = len(hulls) >= 3  # (as nearest_hulls: fewer are all queried)
        if prune:
            diff = self._centres[None] - points[:, None]
            lower = np.linalg.norm(diff, axis=2) - self._radii  # (N, H)
            first = np.argmin(lower, axis=1).tolist()
        known_g, known_d, known_p = -1, 0.0, ft[:3].copy()
        for i in range(n):
            xpos[probe] = points[i]
            cand = hulls
            if prune:  # nearest_hulls on this point's row
                known_g = hulls[first[i]]
                known_d = geom_distance(m, d, known_g, probe, distmax, ft)
                known_p[:] = ft[:3]
                bound = min(known_d, distmax)
                cand = [hulls[k] for k in np.flatnonzero(lower[i] <= bound + PRUNE_MARGIN)]
            best = np.inf
            for g in cand:
                if g == known_g:  # the bound's query: the same call, its answer kept
                    dist, point = known_d, known_p
                else:
                    dist = geom_distance(m, d, g, probe, distmax, ft)
                    point = ft[:3]
                if dist < best:
                    best = dist
                    out_p[i] = point  # point on the hull
            if best < distmax:
                found[i] = True
                out_d[i] = best
            else:  # beyond distmax (MuJoCo then reports distmax and a zero segment)
                out_d[i] = distmax
                out_p[i] = 0.0
        out_n = np.zeros((n, 3))
        delta = points - out_p
        norm = np.linalg.norm(delta, axis=1)
        ok = found & (norm > _NORMAL_EPS)
        sign = np.where(out_d >= 0, 1.0, -1.0)
        out_n[ok] = delta[ok] / norm[ok, None] * sign[ok, None]
        # a query on the surface: its normal from a point stepped out along the direction from
        # the centre (a query beyond distmax has none: its normal stays zero)
        bad = found & (np.linalg.norm(out_n, axis=1) < 0.5)
        if bad.any():
            out_n[bad] = self.nearest(self._stepped_out(points[bad]), distmax).normal
        return SurfacePoint(out_p, out_n, out_d + _PROBE_RADIUS * (out_d < distmax))

    def _stepped_out(self, points: np.ndarray) -> np.ndarray:
        """Points moved 1 mm away from the bbox centre (on-surface queries' normals).  # (N, 3)"""
        lo, hi = self.bbox
        away = points - (lo + hi) / 2
        norm = np.linalg.norm(away, axis=1)
        centre = norm <= _NORMAL_EPS  # the centre itself: up
        away[centre], norm[centre] = (0.0, 0.0, 1.0), 1.0
        away /= norm[:, None]
        return points + 1e-3 * away

    def nearest_serial(self, points: np.ndarray, distmax: float = 1.0) -> SurfacePoint:
        """:meth:`nearest` one point at a time (the reference the fast path must equal; with
        ``prune`` False every hull is queried)."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        n = len(points)
        out_p, out_n, out_d = np.zeros((n, 3)), np.zeros((n, 3)), np.full(n, np.inf)
        m, d, ft = self.model, self.data, self._fromto
        centres = d.geom_xpos[self.hulls]
        radii = m.geom_rbound[self.hulls] + m.geom_rbound[self.probe]
        for i, x in enumerate(points):
            d.geom_xpos[self.probe] = x
            best, best_to = np.inf, None
            lower = np.linalg.norm(centres - x, axis=1) - radii
            hulls = self.hulls
            if self.prune:
                hulls = nearest_hulls(m, d, hulls, self.probe, lower, distmax, ft)
            for g in hulls:
                dist = mujoco.mj_geomDistance(m, d, int(g), self.probe, distmax, ft)
                if dist < best:
                    best, best_to = dist, ft[:3].copy()  # point on the hull
            if best_to is None or best >= distmax:  # beyond distmax
                out_d[i] = distmax
                continue
            out_p[i], out_d[i] = best_to, best
            delta = x - best_to
            norm = np.linalg.norm(delta)
            if norm > _NORMAL_EPS:
                out_n[i] = delta / norm * (1.0 if best >= 0 else -1.0)
        bad = (out_d < distmax) & (np.linalg.norm(out_n, axis=1) < 0.5)
        if bad.any():  # query on the surface: step out along the direction from the centre
            lo, hi = self.bbox
            centre = (lo + hi) / 2
            for i in np.flatnonzero(bad):
                away = points[i] - centre
                norm = np.linalg.norm(away)
                away = away / norm if norm > _NORMAL_EPS else np.array([0.0, 0.0, 1.0])
                again = self.nearest_serial(points[i] + 1e-3 * away, distmax)
                out_n[i] = again.normal[0]
        return SurfacePoint(out_p, out_n, out_d + _PROBE_RADIUS * (out_d < distmax))


def object_points(
    object_xml: Path, n_points: int, rest_pose: np.ndarray, table_height: float
) -> np.ndarray:
    """A fixed subset of hull vertices at ``rest_pose``, in the table frame [m].  # (P, 3)

    Args:
        object_xml: the object's MJCF (decompose artifact).
        n_points: points to return (drawn without replacement when there are enough).
        rest_pose: the object pose on the table (x, y, z [m], qw, qx, qy, qz).  # (7,)
        table_height: height of the table top [m].
    """
    verts = ObjectSurface(object_xml).vertices
    rng = np.random.default_rng(0)  # the same cloud in training and evaluation
    idx = rng.choice(len(verts), n_points, replace=len(verts) < n_points)
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, np.asarray(rest_pose[3:], dtype=np.float64))
    pts = verts[np.sort(idx)] @ rot.reshape(3, 3).T + rest_pose[:3]
    return (pts - np.array([0.0, 0.0, table_height])).astype(np.float32)
