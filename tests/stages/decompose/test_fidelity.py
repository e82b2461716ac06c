"""Collision-fidelity measure on shapes with a known answer (stages/decompose/fidelity.py)."""

import itertools

import manifold3d as m3d
import numpy as np
import pytest
import trimesh

from stages.decompose.fidelity import (
    ScanSurface,
    exposed_samples,
    measure_fidelity,
    union_distance,
)
from stages.decompose.procedural import TriMesh, generate

#: samples per direction (a quarter of the stage's: fast, and still ~1 mm apart on the bowl)
SAMPLES = 5000

BOWL = {"diameter": 0.159, "height": 0.053, "wall": 0.004, "foot_cut": 0.002}


def _hull(points: np.ndarray) -> TriMesh:
    h = trimesh.convex.convex_hull(points)
    return TriMesh(np.asarray(h.vertices, float), np.asarray(h.faces, np.int64))


def _solid(mesh: TriMesh) -> m3d.Manifold:
    return m3d.Manifold(
        m3d.Mesh(
            vert_properties=mesh.vertices.astype(np.float32),
            tri_verts=mesh.faces.astype(np.uint32),
        )
    )


def _cells(mesh: TriMesh, n: int) -> list[TriMesh]:
    """Convex hulls of the connected pieces of the solid cut by an n x n x 1 grid of boxes."""
    solid = _solid(mesh)
    lo, hi = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
    step = (hi - lo) / [n, n, 1]
    hulls = []
    for i, j in itertools.product(range(n), range(n)):
        cell = m3d.Manifold.cube(tuple(step + [0, 0, 0.01]), center=False).translate(
            tuple(lo + step * [i, j, 0] - [0, 0, 0.005])
        )
        for piece in (solid ^ cell).decompose():
            if piece.volume() > 1e-12:
                hulls.append(_hull(np.asarray(piece.to_mesh().vert_properties[:, :3], float)))
    return hulls


def test_a_box_and_its_own_hull_are_exact():
    box = generate("box", {"size": [0.06, 0.16, 0.21]})
    fid = measure_fidelity(box, [_hull(box.vertices)])
    assert fid.max < 1e-6 and fid.p95 < 1e-6  # [mm]
    assert fid.within(0.001, 0.001)


def test_cut_faces_between_pieces_are_not_collision_surface():
    """The box cut into 8 cells: the cut faces lie up to 30 mm inside, but are not measured."""
    box = generate("box", {"size": [0.06, 0.16, 0.21]})
    pieces = _cells(box, 2)
    assert len(pieces) == 4
    pts, owner = exposed_samples(pieces, 4000)
    area = 2 * (0.06 * 0.16 + 0.06 * 0.21 + 0.16 * 0.21)
    cut = 0.16 * 0.21 + 0.06 * 0.21  # both cut planes (one face each way is dropped)
    assert len(pts) / 4000 == pytest.approx(area / (area + 2 * cut), abs=0.03)
    assert set(owner) == {0, 1, 2, 3}
    fid = measure_fidelity(box, pieces, samples=SAMPLES)
    assert fid.max < 1e-3  # [mm]


def test_a_bowl_with_an_open_cavity_is_within_bound():
    bowl = generate("bowl", BOWL)
    pieces = _cells(bowl, 8)  # small curved wall patches: sagitta well under a millimetre
    fid = measure_fidelity(bowl, pieces, samples=SAMPLES)
    assert fid.p95 <= 2.0 and fid.max <= 6.0
    assert fid.p50 < 0.5


def test_a_bowl_capped_by_one_hull_scores_the_depth_of_its_cavity():
    """One convex hull over the bowl: its lid lies over the cavity, the inner bottom under it.

    The lid's centre is as far from the bowl as the cavity is deep (height - wall, 49 mm): the
    extra direction. The inner wall stays within a wall thickness of the outer wall, which is
    collision surface, so the missing direction reads at most the wall (4 mm)."""
    bowl = generate("bowl", BOWL)
    fid = measure_fidelity(bowl, [_hull(bowl.vertices)], samples=SAMPLES)
    depth = (BOWL["height"] - BOWL["wall"]) * 1e3  # [mm]
    assert fid.extra.max == pytest.approx(depth, rel=0.05)
    assert fid.extra.p95 > 10 * 2.0  # an order of magnitude over the bound
    assert fid.missing.max <= BOWL["wall"] * 1e3 + 0.1
    assert not fid.within(2.0, 6.0)
    # blame: the only hull carries the error
    assert fid.hull_error[0] * 1e3 == pytest.approx(depth, rel=0.05)


def test_a_missing_part_shows_in_the_scan_direction_only():
    """Hulls of a mug's cup without its handle: against the mug, the handle is missing (the
    scan direction reads its far side, ~25 mm out); the extra direction reads as against the
    cup alone."""
    mug = generate(
        "mug",
        {
            "diameter": 0.08,
            "height": 0.09,
            "wall": 0.005,
            "bottom": 0.006,
            "handle_span": 0.05,
            "handle_thickness": 0.01,
        },
    )
    cup = _solid(mug) ^ m3d.Manifold.cylinder(0.1, 0.04, circular_segments=96).translate(
        (0, 0, -0.005)
    )
    cup_mesh = cup.to_mesh()
    cup_mesh = TriMesh(
        np.asarray(cup_mesh.vert_properties[:, :3], float), np.asarray(cup_mesh.tri_verts, int)
    )
    hulls = _cells(cup_mesh, 4)
    on_mug = measure_fidelity(mug, hulls, samples=SAMPLES)
    on_cup = measure_fidelity(cup_mesh, hulls, samples=SAMPLES)
    assert on_mug.missing.max > 20.0 and on_cup.missing.max < 10.0
    assert on_mug.extra.p95 == pytest.approx(on_cup.extra.p95, abs=0.3)


def test_sampling_is_deterministic_and_needs_hulls():
    box = generate("box", {"size": [0.05, 0.05, 0.05]})
    a = measure_fidelity(box, _cells(box, 2), samples=2000)
    b = measure_fidelity(box, _cells(box, 2), samples=2000)
    assert a.as_dict() == b.as_dict()
    with pytest.raises(ValueError, match="at least one hull"):
        measure_fidelity(box, [])


def test_a_scan_surface_measures_the_same_and_keeps_its_tree_and_samples():
    """ScanSurface (one proximity tree and sample set for repeated measures) changes nothing."""
    bowl = generate("bowl", BOWL)
    pieces = _cells(bowl, 2)
    surface = ScanSurface(bowl)
    a = measure_fidelity(bowl, pieces, SAMPLES)
    b = measure_fidelity(surface, pieces, SAMPLES)
    c = measure_fidelity(surface, pieces[:3], SAMPLES)  # a second measure on the same surface
    assert a.extra == b.extra and a.missing == b.missing
    assert np.array_equal(a.hull_error, b.hull_error)
    assert c.missing.max > a.missing.max  # one piece fewer leaves a quarter of the bowl bare
    assert surface.samples(SAMPLES, 1) is surface.samples(SAMPLES, 1)


def test_union_distance_reads_a_pit_under_two_hulls_where_the_depth_reads_the_cut():
    """A 3 mm pit 10 mm deep in a block, covered by two hulls that meet on a plane through the
    pit: the measure's depth of the floor is its distance to the cut face (<= 1.5 mm), its
    distance to the union's surface is the pit's depth."""
    w, r, h, floor = 0.02, 0.0015, 0.03, 0.02
    block = m3d.Manifold.cube((2 * w, 2 * w, h), center=False).translate((-w, -w, 0))
    pit = m3d.Manifold.cube((2 * r, 2 * r, h), center=False).translate((-r, -r, floor))
    m = (block - pit).to_mesh()
    scan = TriMesh(np.asarray(m.vert_properties, float)[:, :3], np.asarray(m.tri_verts, np.int64))
    halves = [
        _hull(np.array(list(itertools.product(xs, (-w, w), (0, h))), float))
        for xs in ((-w, 0.0), (0.0, w))
    ]
    fid = measure_fidelity(scan, halves, samples=SAMPLES)
    exact = union_distance(scan, halves, samples=SAMPLES)
    assert fid.missing.max < 2.0  # [mm]: the cut face
    assert 9.0 < exact.max() * 1e3 < 10.01  # the floor 10 mm under the lid (float32 union)
    assert np.percentile(exact, 95) * 1e3 < 0.1  # elsewhere the union is the block's surface
