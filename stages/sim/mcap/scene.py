"""MuJoCo geoms as Foxglove scene primitives, for :mod:`stages.sim.mcap.writer`.

Each drawn body becomes one frame-locked ``foxglove.SceneEntity`` on the body's frame holding its
geoms: box -> cube, sphere -> sphere, capsule -> cylinder + two spheres, cylinder -> cylinder,
ellipsoid -> scaled sphere, plane -> thin cube, mesh -> indexed triangle list (decimated above a
face budget). Geom poses are relative to their body, colours come from the geom or its material.
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np
from foxglove.messages import (
    Color,
    CubePrimitive,
    CylinderPrimitive,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SpherePrimitive,
    Timestamp,
    TriangleListPrimitive,
    Vector3,
)

__all__ = [
    "GOAL_RGBA",
    "PLANE_HALF_EXTENT",
    "SceneGeometry",
    "SceneGeometryError",
    "body_frame_ids",
]

GOAL_RGBA = (0.1, 0.85, 0.25, 0.35)
PLANE_HALF_EXTENT = 1.0  # drawn half size of an infinite plane [m]
PLANE_THICKNESS = 0.002  # drawn thickness of a plane [m]
_G = mujoco.mjtGeom
_NGROUP = 6


class SceneGeometryError(ValueError):
    """Bad argument for :class:`SceneGeometry`."""


def body_frame_ids(model: mujoco.MjModel, world_frame: str) -> list[str]:
    """Frame id per body id: the body name, ``body_<id>`` when unnamed, ``world_frame`` for 0."""
    ids = [world_frame]
    for b in range(1, model.nbody):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b)
        ids.append(name if name else f"body_{b}")
    return ids


def _pose(pos: Sequence[float], quat_wxyz: Sequence[float]) -> Pose:
    w, x, y, z = (float(v) for v in quat_wxyz)
    return Pose(
        position=Vector3(x=float(pos[0]), y=float(pos[1]), z=float(pos[2])),
        orientation=Quaternion(x=x, y=y, z=z, w=w),
    )


def _vec(x: float, y: float, z: float) -> Vector3:
    return Vector3(x=float(x), y=float(y), z=float(z))


class SceneGeometry:
    """Foxglove primitives for the geoms of selected bodies of a model.

    Args:
        model: the compiled model.
        frame_ids: frame id per body id (see :func:`body_frame_ids`).
        bodies: body ids whose geoms are drawn (0 = world body, drawn on the world frame).
        geom_groups: geom groups to draw, each in 0..5.
        max_mesh_faces: meshes with more faces are decimated (fast-simplification) for display.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        frame_ids: Sequence[str],
        bodies: Sequence[int],
        geom_groups: Sequence[int],
        max_mesh_faces: int,
    ) -> None:
        groups = tuple(int(g) for g in geom_groups)
        if not groups or any(not 0 <= g < _NGROUP for g in groups):
            raise SceneGeometryError(
                f"geom_groups must be a non-empty subset of 0..5, got {groups}"
            )
        if max_mesh_faces < 4:
            raise SceneGeometryError(f"max_mesh_faces must be >= 4, got {max_mesh_faces}")
        self.model = model
        self.frame_ids = list(frame_ids)
        self.max_mesh_faces = int(max_mesh_faces)
        self._mesh_cache: dict[int, tuple[list[Point3], list[int]]] = {}
        drawable = {int(b) for b in bodies}
        skipped = []
        self.geoms_by_body: dict[int, list[int]] = {}
        for g in range(model.ngeom):
            body = int(model.geom_bodyid[g])
            if body not in drawable or int(model.geom_group[g]) not in groups:
                continue
            if int(model.geom_type[g]) not in _DRAW:
                skipped.append(g)
                continue
            self.geoms_by_body.setdefault(body, []).append(g)
        self.skipped = tuple(skipped)

    def is_colliding(self, g: int) -> bool:
        """Whether geom ``g`` takes part in collisions (contype or conaffinity set)."""
        return bool(self.model.geom_contype[g] or self.model.geom_conaffinity[g])

    def entities(self, stamp: Timestamp) -> tuple[list[SceneEntity], list[SceneEntity]]:
        """(collision entities, visual entities), one per body that has such geoms."""
        collision, visual = [], []
        for body, geoms in sorted(self.geoms_by_body.items()):
            frame = self.frame_ids[body]
            coll = [g for g in geoms if self.is_colliding(g)]
            vis = [g for g in geoms if not self.is_colliding(g)]
            if coll:
                collision.append(self._entity(f"collision:{frame}", frame, coll, stamp, None))
            if vis:
                visual.append(self._entity(f"visual:{frame}", frame, vis, stamp, None))
        return collision, visual

    def goal_entity(self, body: int | None, frame: str, stamp: Timestamp) -> SceneEntity | None:
        """A translucent copy of ``body``'s collision geoms (all its geoms if none collide)."""
        if body is None:
            return None
        geoms = [g for g in range(self.model.ngeom) if self.model.geom_bodyid[g] == body]
        geoms = [g for g in geoms if int(self.model.geom_type[g]) in _DRAW]
        coll = [g for g in geoms if self.is_colliding(g)]
        return self._entity("goal", frame, coll or geoms, stamp, GOAL_RGBA)

    def _entity(
        self,
        entity_id: str,
        frame: str,
        geoms: Sequence[int],
        stamp: Timestamp,
        rgba: tuple[float, float, float, float] | None,
    ) -> SceneEntity:
        parts: dict[str, list] = {"cubes": [], "spheres": [], "cylinders": [], "triangles": []}
        for g in geoms:
            color = self._color(g, rgba)
            _DRAW[int(self.model.geom_type[g])](self, g, color, parts)
        return SceneEntity(
            timestamp=stamp, frame_id=frame, id=entity_id, frame_locked=True, **parts
        )

    def _color(self, g: int, rgba: tuple[float, float, float, float] | None) -> Color:
        m = self.model
        if rgba is None:
            mat = int(m.geom_matid[g])
            rgba = m.mat_rgba[mat] if mat >= 0 else m.geom_rgba[g]
            # Collision geoms are often hidden in the model (alpha 0); show them faintly.
            if rgba[3] <= 0.0 and self.is_colliding(g):
                rgba = (rgba[0], rgba[1], rgba[2], 0.3)
        r, gr, b, a = (float(v) for v in rgba)
        return Color(r=r, g=gr, b=b, a=a)

    # -- one method per geom type: append primitives into parts ------------------------------
    def _box(self, g: int, color: Color, parts: dict[str, list]) -> None:
        sx, sy, sz = 2.0 * self.model.geom_size[g]
        pose = _pose(self.model.geom_pos[g], self.model.geom_quat[g])
        parts["cubes"].append(CubePrimitive(pose=pose, size=_vec(sx, sy, sz), color=color))

    def _sphere(self, g: int, color: Color, parts: dict[str, list]) -> None:
        d = 2.0 * float(self.model.geom_size[g][0])
        pose = _pose(self.model.geom_pos[g], self.model.geom_quat[g])
        parts["spheres"].append(SpherePrimitive(pose=pose, size=_vec(d, d, d), color=color))

    def _ellipsoid(self, g: int, color: Color, parts: dict[str, list]) -> None:
        sx, sy, sz = 2.0 * self.model.geom_size[g]
        pose = _pose(self.model.geom_pos[g], self.model.geom_quat[g])
        parts["spheres"].append(SpherePrimitive(pose=pose, size=_vec(sx, sy, sz), color=color))

    def _cylinder(self, g: int, color: Color, parts: dict[str, list]) -> None:
        r, half = (float(v) for v in self.model.geom_size[g][:2])
        pose = _pose(self.model.geom_pos[g], self.model.geom_quat[g])
        size = _vec(2 * r, 2 * r, 2 * half)
        parts["cylinders"].append(
            CylinderPrimitive(pose=pose, size=size, bottom_scale=1.0, top_scale=1.0, color=color)
        )

    def _capsule(self, g: int, color: Color, parts: dict[str, list]) -> None:
        self._cylinder(g, color, parts)
        r, half = (float(v) for v in self.model.geom_size[g][:2])
        pos, quat = self.model.geom_pos[g], self.model.geom_quat[g]
        axis = np.zeros(3)
        mujoco.mju_rotVecQuat(axis, np.array([0.0, 0.0, half]), quat)
        for sign in (1.0, -1.0):
            pose = _pose(pos + sign * axis, quat)
            parts["spheres"].append(
                SpherePrimitive(pose=pose, size=_vec(2 * r, 2 * r, 2 * r), color=color)
            )

    def _plane(self, g: int, color: Color, parts: dict[str, list]) -> None:
        sx, sy = (float(v) if v > 0 else PLANE_HALF_EXTENT for v in self.model.geom_size[g][:2])
        pos, quat = self.model.geom_pos[g], self.model.geom_quat[g]
        # The drawn slab sits just below the plane surface.
        offset = np.zeros(3)
        mujoco.mju_rotVecQuat(offset, np.array([0.0, 0.0, -PLANE_THICKNESS / 2]), quat)
        pose = _pose(pos + offset, quat)
        size = _vec(2 * sx, 2 * sy, PLANE_THICKNESS)
        parts["cubes"].append(CubePrimitive(pose=pose, size=size, color=color))

    def _mesh(self, g: int, color: Color, parts: dict[str, list]) -> None:
        mesh = int(self.model.geom_dataid[g])
        if mesh < 0:
            return
        if mesh not in self._mesh_cache:
            self._mesh_cache[mesh] = self._mesh_points(mesh)
        points, indices = self._mesh_cache[mesh]
        pose = _pose(self.model.geom_pos[g], self.model.geom_quat[g])
        parts["triangles"].append(
            TriangleListPrimitive(pose=pose, points=points, color=color, indices=indices)
        )

    def _mesh_points(self, mesh: int) -> tuple[list[Point3], list[int]]:
        m = self.model
        v0, nv = int(m.mesh_vertadr[mesh]), int(m.mesh_vertnum[mesh])
        f0, nf = int(m.mesh_faceadr[mesh]), int(m.mesh_facenum[mesh])
        verts = np.asarray(m.mesh_vert[v0 : v0 + nv], dtype=np.float64)  # (V, 3)
        faces = np.asarray(m.mesh_face[f0 : f0 + nf], dtype=np.int64)  # (F, 3)
        if nf > self.max_mesh_faces:
            import fast_simplification  # only needed for large (visual) meshes

            verts, faces = fast_simplification.simplify(
                verts, faces.astype(np.int32), target_count=self.max_mesh_faces
            )
        points = [Point3(x=x, y=y, z=z) for x, y, z in np.asarray(verts).tolist()]
        return points, np.asarray(faces, dtype=np.int64).reshape(-1).tolist()


_DRAW = {
    int(_G.mjGEOM_BOX): SceneGeometry._box,
    int(_G.mjGEOM_SPHERE): SceneGeometry._sphere,
    int(_G.mjGEOM_ELLIPSOID): SceneGeometry._ellipsoid,
    int(_G.mjGEOM_CYLINDER): SceneGeometry._cylinder,
    int(_G.mjGEOM_CAPSULE): SceneGeometry._capsule,
    int(_G.mjGEOM_PLANE): SceneGeometry._plane,
    int(_G.mjGEOM_MESH): SceneGeometry._mesh,
}
