"""Writes an object's MJCF and meshes (object contract) and self-checks them in MuJoCo."""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple
from xml.sax.saxutils import quoteattr

import mujoco
import numpy as np

from .procedural import TriMesh

__all__ = ["SelfCheck", "hull_name", "self_check", "write_obj", "write_object_mjcf"]


class SelfCheck(NamedTuple):
    """Outcome of the drop-on-a-plane self-check."""

    ok: bool
    reason: str  # '' when ok
    settle_time: float  # simulated [s]
    penetration: float  # deepest hull point below the plane after settling [m] (>0 = below)
    speed: float  # final linear speed [m/s]
    angular_speed: float  # final angular speed [rad/s]
    warnings: dict[str, int]  # MuJoCo warning counts (non-zero only)

    def as_dict(self) -> dict:
        return {
            k: (float(v) if isinstance(v, np.floating) else v) for k, v in self._asdict().items()
        }


def hull_name(index: int) -> str:
    """Deterministic name of hull ``index``: hull_000, hull_001, ..."""
    return f"hull_{index:03d}"


def write_obj(path: Path, mesh: TriMesh) -> None:
    """Writes a geometry-only OBJ with fixed formatting (byte-identical for identical input)."""
    lines = [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in mesh.vertices.tolist()]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in mesh.faces.tolist()]
    path.write_text("\n".join(lines) + "\n")


def _fmt(values) -> str:
    return " ".join(f"{float(v):.9g}" for v in values)


def write_object_mjcf(
    out_dir: Path,
    object_id: str,
    hull_count: int,
    mass: float,
    com: np.ndarray,
    inertia: np.ndarray,
    friction: float,
) -> Path:
    """Writes object.xml (meshes must already sit in out_dir as visual.obj, hull_NNN.obj).

    Args:
        out_dir: object directory.
        object_id: model name.
        hull_count: number of hull meshes.
        mass: [kg].
        com: (3,) centre of mass in the body frame [m].
        inertia: (3, 3) inertia about the com [kg m^2].
        friction: sliding friction coefficient.

    Returns:
        Path of object.xml.
    """
    full = (
        inertia[0, 0],
        inertia[1, 1],
        inertia[2, 2],
        inertia[0, 1],
        inertia[0, 2],
        inertia[1, 2],
    )
    meshes = ['    <mesh name="visual" file="visual.obj" inertia="shell"/>']
    geoms = [
        '      <geom name="visual" type="mesh" mesh="visual" group="2" contype="0" '
        'conaffinity="0" density="0"/>'
    ]
    for i in range(hull_count):
        name = hull_name(i)
        meshes.append(f'    <mesh name="{name}" file="{name}.obj"/>')
        geoms.append(
            f'      <geom name="{name}" type="mesh" mesh="{name}" group="3" '
            f'density="0" friction="{friction:.6g} 0.005 0.0001"/>'
        )
    xml = (
        "\n".join(
            [
                f"<mujoco model={quoteattr(object_id)}>",
                '  <compiler angle="radian" meshdir="."/>',
                "  <asset>",
                *meshes,
                "  </asset>",
                "  <worldbody>",
                '    <body name="object">',
                '      <freejoint name="object_free"/>',
                f'      <inertial pos="{_fmt(com)}" mass="{mass:.9g}" fullinertia="{_fmt(full)}"/>',
                *geoms,
                "    </body>",
                "  </worldbody>",
                "</mujoco>",
            ]
        )
        + "\n"
    )
    path = out_dir / "object.xml"
    path.write_text(xml)
    return path


def _hull_points_world(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    pts = []
    for g in range(model.ngeom):
        if model.geom_type[g] != mujoco.mjtGeom.mjGEOM_MESH or model.geom_group[g] != 3:
            continue
        m = model.geom_dataid[g]
        adr, num = model.mesh_vertadr[m], model.mesh_vertnum[m]
        v = model.mesh_vert[adr : adr + num]  # (n, 3) mesh frame
        pts.append(v @ data.geom_xmat[g].reshape(3, 3).T + data.geom_xpos[g])
    return np.concatenate(pts)


def self_check(
    xml_path: Path,
    settle_time: float,
    timestep: float,
    sink_tolerance: float,
    settle_speed: float,
) -> SelfCheck:
    """Compiles object.xml, drops it on a plane from 5 mm and checks that it settles.

    Passes when the model compiles, no MuJoCo warning fires, the state stays finite, the
    deepest hull point ends less than ``sink_tolerance`` below the plane and the final linear
    speed is under ``settle_speed``.

    Args:
        xml_path: the object's MJCF.
        settle_time: simulated time in [s].
        timestep: [s].
        sink_tolerance: [m].
        settle_speed: [m/s].
    """
    try:
        spec = mujoco.MjSpec.from_file(str(xml_path))
        spec.option.timestep = timestep
        spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[1, 1, 0.1])
        model = spec.compile()
    except Exception as exc:
        return SelfCheck(
            False,
            f"does not compile: {str(exc).splitlines()[0]}",
            0.0,
            float("nan"),
            float("nan"),
            float("nan"),
            {},
        )
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    data.qpos[2] = -_hull_points_world(model, data)[:, 2].min() + 0.005
    steps = int(round(settle_time / timestep))
    for _ in range(steps):
        mujoco.mj_step(model, data)
    mujoco.mj_kinematics(model, data)
    warnings = {
        mujoco.mjtWarning(i).name: int(data.warning[i].number)
        for i in range(len(data.warning))
        if data.warning[i].number
    }
    finite = bool(np.isfinite(data.qpos).all() and np.isfinite(data.qvel).all())
    penetration = float(-_hull_points_world(model, data)[:, 2].min()) if finite else float("inf")
    speed = float(np.linalg.norm(data.qvel[:3])) if finite else float("inf")
    ang = float(np.linalg.norm(data.qvel[3:6])) if finite else float("inf")
    reason = ""
    if warnings:
        reason = f"MuJoCo warnings {warnings}"
    elif not finite:
        reason = "state became non-finite"
    elif penetration > sink_tolerance:
        reason = (
            f"sinks {penetration * 1e3:.2f} mm into the plane (tolerance "
            f"{sink_tolerance * 1e3:.2f} mm)"
        )
    elif speed > settle_speed:
        reason = f"still moving at {speed:.3g} m/s after {settle_time} s (limit {settle_speed})"
    return SelfCheck(not reason, reason, steps * timestep, penetration, speed, ang, warnings)
