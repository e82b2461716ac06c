"""Object MJCF files of decompose artifacts: loading them as MjSpecs and where they rest.

Shared by the scene builder and by the stages that query an object on its own (contact
surfaces), so both resolve mesh paths and report bad files the same way.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

__all__ = ["SceneError", "load_mjcf_spec", "load_object_spec", "lowest_point"]


class SceneError(ValueError):
    """Invalid scene parameters or object file."""


def load_mjcf_spec(path: Path, what: str) -> mujoco.MjSpec:
    """An MJCF file as an MjSpec with its mesh paths made absolute (its ``meshdir`` resolved
    against the file's folder), for attaching into another spec.

    Raises:
        SceneError: the file is missing or does not parse (``what`` names it: "object", ...).
    """
    path = Path(path)
    if not path.is_file():
        raise SceneError(f"{what} MJCF {str(path)!r} does not exist")
    try:
        spec = mujoco.MjSpec.from_file(str(path))
    except ValueError as exc:
        raise SceneError(f"{what} MJCF {str(path)!r} does not parse: {exc}") from None
    meshdir = (path.parent / (spec.meshdir or ".")).resolve()
    for mesh in spec.meshes:
        if mesh.file:
            mesh.file = str((meshdir / mesh.file).resolve())
    spec.meshdir = ""
    return spec


def load_object_spec(object_xml: Path) -> mujoco.MjSpec:
    """The object MJCF of a decompose artifact as an MjSpec, mesh paths made absolute.

    Raises:
        SceneError: the file is missing, does not parse or has no body ``object``.
    """
    spec = load_mjcf_spec(object_xml, "object")
    if spec.body("object") is None:
        names = [b.name for b in spec.bodies if b.name and b.name != "world"]
        raise SceneError(f"object MJCF {str(object_xml)!r} has no body 'object'; bodies: {names}")
    return spec


def lowest_point(spec: mujoco.MjSpec) -> float:
    """Lowest z of the object's colliding geoms in its body frame [m]."""
    model = spec.compile()
    data = mujoco.MjData(model)
    bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "object")
    data.qpos[:] = model.qpos0
    jnt = model.body_jntadr[bid]
    if jnt >= 0:  # freejoint: put the body at the origin, identity orientation
        adr = model.jnt_qposadr[jnt]
        data.qpos[adr : adr + 7] = (0, 0, 0, 1, 0, 0, 0)
    mujoco.mj_kinematics(model, data)
    zmin = np.inf
    for g in np.flatnonzero(model.geom_bodyid == bid):
        if model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0:
            continue
        rot, pos = data.geom_xmat[g].reshape(3, 3), data.geom_xpos[g]
        if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH:
            mid = model.geom_dataid[g]
            adr, n = model.mesh_vertadr[mid], model.mesh_vertnum[mid]
            local = model.mesh_vert[adr : adr + n].astype(np.float64)  # (n, 3)
        else:
            center, half = model.geom_aabb[g, :3], model.geom_aabb[g, 3:]
            signs = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T
            local = center + signs * half  # (8, 3)
        zmin = min(zmin, float((local @ rot.T + pos)[:, 2].min()))
    if not np.isfinite(zmin):
        raise SceneError("object has no colliding geom to rest on the table")
    return zmin
