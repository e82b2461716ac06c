"""Mesh generators for the procedural object catalog (assets/objects/catalog.yaml).

Every generator returns a closed, consistently wound triangle mesh in [m], z up in the object's
natural resting orientation, resting on z = 0. Solids are built with manifold3d (revolved
profiles and booleans), so the results are watertight by construction.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, NamedTuple

import manifold3d as m3d
import numpy as np

__all__ = ["SHAPE_KINDS", "TriMesh", "generate"]

_SEGMENTS = 48  # circular segments of revolved shapes


class TriMesh(NamedTuple):
    """A triangle mesh."""

    vertices: np.ndarray  # (V, 3) float64, [m]
    faces: np.ndarray  # (F, 3) int64


def _to_mesh(solid: m3d.Manifold) -> TriMesh:
    mesh = solid.to_mesh()
    return TriMesh(
        np.asarray(mesh.vert_properties[:, :3], dtype=np.float64),
        np.asarray(mesh.tri_verts, dtype=np.int64),
    )


def _revolve(profile: list[tuple[float, float]]) -> m3d.Manifold:
    """Revolves an (r, z) polygon (counter-clockwise, r >= 0) about the z axis."""
    return m3d.Manifold.revolve(m3d.CrossSection([profile]), circular_segments=_SEGMENTS)


def _cylinder(d: Mapping[str, Any]) -> m3d.Manifold:
    return m3d.Manifold.cylinder(d["height"], d["diameter"] / 2, circular_segments=_SEGMENTS)


def _box(d: Mapping[str, Any]) -> m3d.Manifold:
    return m3d.Manifold.cube(tuple(d["size"]), center=True).translate((0, 0, d["size"][2] / 2))


def _sphere(d: Mapping[str, Any]) -> m3d.Manifold:
    r = d["diameter"] / 2
    return m3d.Manifold.sphere(r, circular_segments=_SEGMENTS).translate((0, 0, r))


def _stick(d: Mapping[str, Any]) -> m3d.Manifold:
    """A cylinder lying on its side, axis along x."""
    r, length = d["diameter"] / 2, d["length"]
    solid = m3d.Manifold.cylinder(length, r, circular_segments=_SEGMENTS, center=True)
    return solid.rotate((0, 90, 0)).translate((0, 0, r))


def _mug(d: Mapping[str, Any]) -> m3d.Manifold:
    """Open cylindrical cup with a bottom, plus a half-torus handle on the +x side."""
    r_out, h, wall, bottom = d["diameter"] / 2, d["height"], d["wall"], d["bottom"]
    r_in = r_out - wall
    cup = _revolve([(0, 0), (r_out, 0), (r_out, h), (r_in, h), (r_in, bottom), (0, bottom)])
    # Handle: a torus of tube radius t in the xz plane, centred on the cup wall at mid height.
    t, span = d["handle_thickness"] / 2, d["handle_span"]
    ring_r = span / 2
    ring = m3d.CrossSection.circle(t, _SEGMENTS // 2).translate((ring_r, 0))
    torus = m3d.Manifold.revolve(ring, circular_segments=_SEGMENTS).rotate((90, 0, 0))
    outer_half = m3d.Manifold.cube((ring_r + t, 2 * t, 2 * (ring_r + t)), center=False)
    outer_half = outer_half.translate((0, -t, -(ring_r + t)))
    handle = (torus ^ outer_half).translate((r_out - wall / 2, 0, h / 2))
    return cup + handle


def _bowl(d: Mapping[str, Any]) -> m3d.Manifold:
    """Spherical-cap shell cut flat at the bottom (a small foot), rim diameter and height given."""
    a, h, wall, cut = d["diameter"] / 2, d["height"], d["wall"], d["foot_cut"]
    if not 0 < cut < wall:
        raise ValueError(f"bowl foot_cut={cut} must be in (0, wall={wall})")
    h_s = h + cut  # height of the uncut cap
    radius = (a * a + h_s * h_s) / (2 * h_s)  # sphere through the rim and the lowest point
    segments = 2 * _SEGMENTS
    outer = m3d.Manifold.sphere(radius, circular_segments=segments)
    inner = m3d.Manifold.sphere(radius - wall, circular_segments=segments)
    shell = (outer - inner).translate((0, 0, radius))
    slab = m3d.Manifold.cube((4 * radius, 4 * radius, h), center=True).translate(
        (0, 0, cut + h / 2)
    )
    return (shell ^ slab).translate((0, 0, -cut))


def _brick(d: Mapping[str, Any]) -> m3d.Manifold:
    """Lego-Duplo-like brick: open-bottom box with a grid of studs on top."""
    sx, sy, sz = d["size"]
    wall = d["wall"]
    shell = m3d.Manifold.cube((sx, sy, sz), center=True).translate((0, 0, sz / 2))
    cavity = m3d.Manifold.cube((sx - 2 * wall, sy - 2 * wall, sz - wall), center=True)
    shell = shell - cavity.translate((0, 0, (sz - wall) / 2 - 1e-4))
    nx, ny = d["studs"]
    r, sh = d["stud_diameter"] / 2, d["stud_height"]
    studs = []
    for i in range(nx):
        for j in range(ny):
            x = (i + 0.5) * sx / nx - sx / 2
            y = (j + 0.5) * sy / ny - sy / 2
            stud = m3d.Manifold.cylinder(sh + 1e-4, r, circular_segments=24)
            studs.append(stud.translate((x, y, sz - 1e-4)))
    return m3d.Manifold.batch_boolean([shell, *studs], m3d.OpType.Add)


def _shell(d: Mapping[str, Any]) -> m3d.Manifold:
    """A rounded low shell (computer-mouse-like): an elliptic footprint ``size[0] x size[1]``,
    straight sides up to ``base``, then a half-ellipsoid dome up to ``size[2]``."""
    (sx, sy, sz), base = d["size"], d["base"]
    if not 0 < base < sz:
        raise ValueError(f"shell base={base} must be in (0, height={sz})")
    foot = m3d.Manifold.cylinder(base, 1.0, circular_segments=_SEGMENTS).scale((sx / 2, sy / 2, 1))
    dome = m3d.Manifold.sphere(1.0, circular_segments=_SEGMENTS).scale((sx / 2, sy / 2, sz - base))
    upper = m3d.Manifold.cube((sx, sy, sz), center=True).translate((0, 0, sz / 2))
    return (foot + dome.translate((0, 0, base))) ^ upper


_GENERATORS: dict[str, Callable[[Mapping[str, Any]], m3d.Manifold]] = {
    "cylinder": _cylinder,
    "box": _box,
    "sphere": _sphere,
    "stick": _stick,
    "mug": _mug,
    "bowl": _bowl,
    "brick": _brick,
    "shell": _shell,
}

#: Shape kinds the catalog may use.
SHAPE_KINDS: tuple[str, ...] = tuple(_GENERATORS)


def generate(shape: str, dims: Mapping[str, Any]) -> TriMesh:
    """Builds the mesh of one catalog entry.

    Args:
        shape: one of SHAPE_KINDS.
        dims: the entry's dimensions in [m] (keys depend on the shape; see catalog.yaml).

    Returns:
        A closed mesh in [m], resting on z = 0.

    Raises:
        ValueError: unknown shape or missing/invalid dimension.
    """
    if shape not in _GENERATORS:
        raise ValueError(f"unknown procedural shape {shape!r}; valid: {SHAPE_KINDS}")
    try:
        solid = _GENERATORS[shape](dims)
    except KeyError as exc:
        raise ValueError(f"procedural shape {shape!r} needs dimension {exc.args[0]!r}") from None
    if solid.is_empty() or solid.volume() <= 0:
        raise ValueError(f"procedural shape {shape!r} with dims {dict(dims)} is empty")
    return _to_mesh(solid)
