"""Adaptive hull budget (stages/decompose/adaptive.py) on procedural shapes."""

import dataclasses
import itertools

import manifold3d as m3d
import numpy as np
import pytest
import trimesh

from stages.decompose import adaptive
from stages.decompose.adaptive import adaptive_hulls, excess, unmerge
from stages.decompose.config import DecomposeConfig
from stages.decompose.convex import decompose_convex, merge_parts
from stages.decompose.fidelity import measure_fidelity, union_distance
from stages.decompose.mesh import clean_mesh, decimate
from stages.decompose.procedural import TriMesh, generate

BOWL = {"diameter": 0.159, "height": 0.053, "wall": 0.004, "foot_cut": 0.002}

#: cheap CoACD; two hulls for the fixed pipeline (a bowl's cavity is then capped)
CFG = DecomposeConfig(
    decimate_faces=500,
    threshold=0.04,
    max_convex_hull=2,
    hull_cap=40,
    min_threshold=0.04,  # no re-decomposition: only the guarded merge adapts
    resolution=1000,
    mcts_nodes=5,
    mcts_iterations=10,
    mcts_max_depth=1,
)


def _bowl():
    mesh = clean_mesh(generate("bowl", BOWL))
    return mesh, decimate(mesh, CFG.decimate_faces)


def test_objects_within_bound_keep_the_fixed_pipelines_hulls():
    box = clean_mesh(generate("box", {"size": [0.06, 0.1, 0.2]}))
    first = decompose_convex(box, CFG)
    res = adaptive_hulls(box, box, CFG, first)
    assert res.rounds == 0 and res.hulls is first.hulls and res.parts is first.parts
    assert res.fidelity.within(CFG.fidelity_p95, CFG.fidelity_max)


@pytest.mark.slow
def test_the_guarded_merge_opens_a_capped_cavity():
    mesh, coarse = _bowl()
    first = decompose_convex(coarse, CFG)
    assert len(first.hulls) == 2
    res = adaptive_hulls(mesh, coarse, CFG, first)
    capped = adaptive_hulls(mesh, coarse, dataclasses.replace(CFG, hull_cap=2), first)
    assert capped.rounds == 0 and capped.fidelity.extra.max > 30  # [mm]: the lid
    assert res.rounds == 1 and res.threshold == CFG.threshold  # the same CoACD parts
    assert 2 < len(res.hulls) <= CFG.hull_cap
    assert res.fidelity.extra.max < capped.fidelity.extra.max / 4
    assert res.fidelity.p95 < capped.fidelity.p95 / 4


@pytest.mark.slow
def test_refinement_re_decomposes_at_a_lower_threshold():
    mesh, coarse = _bowl()
    """Parts too coarse at threshold 0.16: the guarded merge cannot help, one re-decomposition
    at 0.08 (the floor) follows the wall closer."""
    cfg = dataclasses.replace(CFG, threshold=0.16, min_threshold=0.08, threshold_step=0.5)
    first = decompose_convex(coarse, cfg)
    fixed = adaptive_hulls(
        mesh, coarse, dataclasses.replace(cfg, hull_cap=2, min_threshold=0.16), first
    )
    res = adaptive_hulls(mesh, coarse, cfg, first)
    assert not fixed.fidelity.within(cfg.fidelity_p95, cfg.fidelity_max)
    assert res.threshold == 0.08 and res.rounds == 1 + (len(first.parts) > cfg.max_convex_hull)
    assert len(res.hulls) <= cfg.hull_cap
    assert res.fidelity.max < fixed.fidelity.max / 2


def test_the_budget_is_validated():
    with pytest.raises(ValueError, match="decompose.hull_cap"):
        DecomposeConfig(max_convex_hull=24, hull_cap=12)
    with pytest.raises(ValueError, match="decompose.fidelity_max"):
        DecomposeConfig(fidelity_p95=3.0, fidelity_max=2.0)


def test_refinement_stops_when_a_re_decomposition_does_not_get_closer(monkeypatch):
    """A sphere decomposed from a 200-face decimation: every threshold gives the same single
    hull, so a bound tighter than the decimation's chord error (~0.5 mm) is out of reach. One
    re-decomposition shows no progress and ends the refinement (not three down to the floor);
    the fixed pipeline's hulls, the least out of bound, are kept."""
    sphere = clean_mesh(generate("sphere", {"diameter": 0.07}))
    coarse = decimate(sphere, 200)
    cfg = dataclasses.replace(
        CFG,
        threshold=0.16,
        min_threshold=0.02,
        threshold_step=0.5,
        fidelity_p95=0.05,
        fidelity_max=0.1,
    )
    first = decompose_convex(coarse, cfg)
    assert len(first.hulls) == 1
    calls = []
    real = adaptive.coacd_parts
    monkeypatch.setattr(
        adaptive, "coacd_parts", lambda m, c: calls.append(c.threshold) or real(m, c)
    )
    res = adaptive_hulls(sphere, coarse, cfg, first)
    assert calls == [0.08]  # not 0.08, 0.04, 0.02
    assert res.hulls is first.hulls and res.rounds == 0 and res.threshold == 0.16
    assert not res.fidelity.within(cfg.fidelity_p95, cfg.fidelity_max)
    assert excess(res.fidelity, cfg) == pytest.approx(res.fidelity.max - 0.1)


def test_excess_is_the_larger_overshoot_and_zero_within():
    fid = measure_fidelity(*_box_and_hull())
    assert excess(fid, CFG) == 0.0
    tight = dataclasses.replace(CFG, fidelity_p95=0.05, fidelity_max=0.1)
    loose = measure_fidelity(_box_and_hull()[0], [_box_and_hull(grow=0.003)[1][0]])
    assert loose.max > 2.9  # [mm]: the hull stands 3 mm off the box
    assert excess(loose, tight) == pytest.approx(max(loose.p95 - 0.05, loose.max - 0.1))


def _box_and_hull(grow: float = 0.0):
    box = clean_mesh(generate("box", {"size": [0.06, 0.1, 0.2]}))
    big = clean_mesh(generate("box", {"size": [0.06 + 2 * grow, 0.1 + 2 * grow, 0.2 + 2 * grow]}))
    hull = TriMesh(big.vertices - [0, 0, grow], big.faces)
    return box, [hull]


@pytest.mark.slow
@pytest.mark.parametrize("cap", [4, 6])
def test_at_the_cap_the_least_far_re_merge_is_kept_only_where_it_is_less_out_of_bound(cap):
    """The bowl's 52 CoACD parts forced down to 4 (or 6) hulls: blocked merges must be taken,
    the bound is out of reach, no re-decomposition (floor = threshold). The parts are merged
    again taking the blocked merges least far first; the result is whichever of the two is
    less out of bound (at 4 hulls the least-far one, at 6 the least-volume one, measured)."""
    mesh, coarse = _bowl()
    cfg = dataclasses.replace(CFG, hull_cap=cap)
    first = decompose_convex(coarse, cfg)
    assert len(first.parts) > cap
    guard = adaptive.SurfaceGuard(mesh, cfg.fidelity_p95 * 1e-3)
    by_volume = merge_parts(first.parts, cfg, guard)
    least_far = merge_parts(first.parts, cfg, guard, least_far=True)
    e_volume = excess(measure_fidelity(mesh, by_volume), cfg)
    e_far = excess(measure_fidelity(mesh, least_far), cfg)
    assert (e_far < e_volume) == (cap == 4)
    res = adaptive_hulls(mesh, coarse, cfg, first)
    assert len(res.hulls) == cap
    assert excess(res.fidelity, cfg) == min(e_volume, e_far)
    assert res.rounds == (2 if e_far < e_volume else 1)


# --- step 4: a merge that caps a narrow deep pit is split back into its parts ----------------

#: a 40 x 40 x 30 mm block with a 3 x 3 mm pit 10 mm deep in its top, and five exact convex
#: parts whose union is the block less the pit: the base under the pit's floor, four frame
#: blocks around the pit
_W, _R, _H, _FLOOR = 0.02, 0.0015, 0.03, 0.02


def _box(lo, hi) -> TriMesh:
    corners = np.array(list(itertools.product(*zip(lo, hi, strict=True))), float)
    h = trimesh.convex.convex_hull(corners)
    return TriMesh(np.asarray(h.vertices, float), np.asarray(h.faces, np.int64))


def _pit_block() -> tuple[TriMesh, list[TriMesh]]:
    block = m3d.Manifold.cube((2 * _W, 2 * _W, _H), center=False).translate((-_W, -_W, 0))
    pit = m3d.Manifold.cube((2 * _R, 2 * _R, _H), center=False).translate((-_R, -_R, _FLOOR))
    m = (block - pit).to_mesh()
    scan = TriMesh(np.asarray(m.vert_properties, float)[:, :3], np.asarray(m.tri_verts, np.int64))
    parts = [
        _box((-_W, -_W, 0), (_W, _W, _FLOOR)),
        _box((-_W, -_W, _FLOOR), (-_R, _W, _H)),
        _box((_R, -_W, _FLOOR), (_W, _W, _H)),
        _box((-_R, -_W, _FLOOR), (_R, -_R, _H)),
        _box((-_R, _R, _FLOOR), (_R, _W, _H)),
    ]
    return scan, parts


#: one hull for the fixed pipeline (the pit capped), no re-decomposition (no CoACD run)
PIT_CFG = DecomposeConfig(
    max_convex_hull=1, hull_cap=8, min_threshold=CFG.threshold, threshold=CFG.threshold
)


def test_a_capped_pit_is_split_back_into_the_parts_that_keep_it_open():
    scan, parts = _pit_block()
    first = (merge_parts(parts, PIT_CFG), parts)
    assert (
        len(first[0]) == 1
    )  # the pit's 1.5 mm lid passes the surface guard: it adds no far surface
    capped = measure_fidelity(scan, first[0])
    assert capped.missing.max > 9  # [mm]: the pit's floor under the lid
    res = adaptive_hulls(scan, scan, PIT_CFG, first)
    assert res.rounds == 2  # round 1 (the guarded merge: capped again), then step 4
    assert len(res.hulls) == 5 and all(any(h is p for p in parts) for h in res.hulls)
    assert res.fidelity.within(PIT_CFG.fidelity_p95, PIT_CFG.fidelity_max)
    assert res.fidelity.max < 1 < capped.max
    assert union_distance(scan, res.hulls).max() * 1e3 < 1


def test_a_pit_within_the_bound_keeps_its_cap():
    """The step runs only where the bound is missed: with a 12 mm bound the cap stays."""
    scan, parts = _pit_block()
    cfg = dataclasses.replace(PIT_CFG, fidelity_max=12.0)
    first = (merge_parts(parts, cfg), parts)
    res = adaptive_hulls(scan, scan, cfg, first)
    assert res.rounds == 0 and res.hulls is first[0]


def test_the_split_is_kept_only_where_it_uncovers_the_pit():
    """Parts that cap the pit themselves (the top layer one block): splitting the merged hull
    back leaves the floor buried, so the guarded merge's hull stays."""
    scan, _ = _pit_block()
    parts = [_box((-_W, -_W, 0), (_W, _W, _FLOOR)), _box((-_W, -_W, _FLOOR), (_W, _W, _H))]
    first = (merge_parts(parts, PIT_CFG), parts)
    res = adaptive_hulls(scan, scan, PIT_CFG, first)
    assert res.rounds == 1 and len(res.hulls) == 1  # round 1 only; step 4 tried, not kept
    assert not res.fidelity.within(PIT_CFG.fidelity_p95, PIT_CFG.fidelity_max)


def test_unmerge_replaces_only_the_hulls_over_the_points():
    _, parts = _pit_block()
    top = merge_parts(parts[1:], dataclasses.replace(PIT_CFG, max_convex_hull=1))[0]
    hulls = [parts[0], top]
    floor = np.array([[0.0, 0.0, _FLOOR + 1e-4]])
    out = unmerge(hulls, parts, floor)
    assert out[0] is parts[0] and [id(h) for h in out[1:]] == [id(p) for p in parts[1:]]
    base = unmerge(hulls, parts, np.array([[0.0, 0.0, 0.01]]))  # in the base: its one part
    assert len(base) == 2 and base[0] is parts[0] and base[1] is top
    above = unmerge(hulls, parts, np.array([[0.0, 0.0, 0.05]]))  # in no hull: nothing split
    assert len(above) == 2 and above[0] is parts[0] and above[1] is top
