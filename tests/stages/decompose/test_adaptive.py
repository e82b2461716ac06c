"""Adaptive hull budget (stages/decompose/adaptive.py) on procedural shapes."""

import dataclasses

import pytest

from stages.decompose.adaptive import adaptive_hulls
from stages.decompose.config import DecomposeConfig
from stages.decompose.convex import decompose_convex
from stages.decompose.mesh import clean_mesh, decimate
from stages.decompose.procedural import generate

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
