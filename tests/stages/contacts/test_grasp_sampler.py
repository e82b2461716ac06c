"""The lazy, batched grasp sampler returns exactly the eager reference's samples and rows."""

import numpy as np
import pytest

from pipeline.registry import item_rng
from stages.contacts.acceptance import Acceptor
from stages.contacts.chunk import WorkItem, run_chunk
from stages.contacts.config import ContactsConfig
from stages.contacts.grasp_sampler import min_rank, sample_grasps
from stages.contacts.sampling import _flat_axes, _grasp_start_pose, pad_frames
from stages.sim.scene_config import scene_from_config
from stages.sim.surface import ObjectSurface


def _context(xml):
    cfg = ContactsConfig()
    scene = scene_from_config(cfg, xml)
    surface = ObjectSurface(xml)
    return cfg, scene, surface


@pytest.mark.parametrize("mode", ["grasp", "hold"])
def test_lazy_samples_are_the_eager_ones_bit_for_bit(can_xml, mode):
    cfg, scene, surface = _context(can_xml)
    ids = range(3)
    fast_acc = Acceptor(cfg, scene, surface)
    ref_acc = Acceptor(cfg, scene, surface, reference=True)
    fast = sample_grasps(
        cfg, mode, scene, surface, [item_rng(3, i) for i in ids], fast_acc.blocked, fast_acc
    )
    ref = sample_grasps(
        cfg,
        mode,
        scene,
        surface,
        [item_rng(3, i) for i in ids],
        ref_acc.blocked,
        ref_acc,
        eager=True,
    )
    for a, b in zip(fast, ref, strict=True):
        for x, y in zip(a, b, strict=True):
            assert np.array_equal(x, y)


@pytest.mark.slow
def test_fast_chunk_accepts_exactly_what_the_reference_accepts(mug_xml):
    """The whole chunk (sampling, IK, repair, the unchanged MuJoCo acceptance check): the
    fast path's rows and rejection counts equal the reference path's, so it can neither
    accept a configuration the reference rejects nor lose one it accepts."""
    cfg = ContactsConfig()
    for mode in ("grasp", "hold"):
        item = WorkItem("mug", str(mug_xml), mode, 0, 3, 100)
        ref = run_chunk(cfg, item, reference=True)
        new = run_chunk(cfg, item)
        assert new.rejected == ref.rejected
        assert set(new.rows) == set(ref.rows)
        for key, col in ref.rows.items():
            assert np.array_equal(new.rows[key], col), key
        assert len(ref.rows["config_id"]) + sum(ref.rejected.values()) == 3


def test_min_rank_is_a_bound_of_the_drawn_start_poses(can_xml):
    """The can: no site is narrower than a pinch, so no free-thumb start pose has a fit
    before rank 2; with the hold mode's held thumb the bound is 0."""
    cfg, scene, surface = _context(can_xml)
    assert min_rank(cfg.sampling("grasp"), surface) == 2
    assert min_rank(cfg.sampling("hold"), surface) == 0
    axes = _flat_axes(surface)
    for i in range(40):
        placed = _grasp_start_pose(cfg, scene, surface, item_rng(5, i), axes)[2]
        assert placed.all()  # no pinch


def test_touching_skips_only_fits_that_cannot_grasp(mug_xml):
    """The early-out filter (``full=False``) returns the full filter's fingers whenever those
    make a grasp (the thumb and ``need`` fingers) and None otherwise; the full filter is the
    side check and then every pad checked (the sampler's original order)."""
    from stages.contacts.grasp import STANDOFF
    from stages.contacts.grasp_sampler import _close, _on_side, _touching
    from stages.contacts.sampling import Sample
    from stages.contacts.solve import solve_grasp_fits

    cfg, scene, surface = _context(mug_xml)
    acc = Acceptor(cfg, scene, surface)
    axes = _flat_axes(surface)
    thumb = len(scene.hand.fingers) - 1
    results = set()
    for i in range(240):  # at least 24 samples, and on until both outcomes occurred
        if i >= 24 and results == {True, False}:
            break
        wrist, q, placed, point, normal, _ = _grasp_start_pose(
            cfg, scene, surface, item_rng(7, i), axes
        )
        goal = point + STANDOFF * normal + scene.object_rest_pose[:3]
        fit = Sample(wrist, q, placed, goal, normal)
        sol = solve_grasp_fits(cfg.sampling("grasp"), [fit], np.array([False]))
        wrist, q = sol.wrist[0], sol.q[0]
        q, _, touched = _close(scene, acc, wrist, q, placed)
        pinch = not placed.all()
        want = touched & _on_side(cfg, scene, surface, wrist, q, pinch=pinch)
        acc.set(wrist, q)
        want &= np.array([acc.on_pad(f) for f in range(len(want))])
        for need in (1, 2, 3):
            full = _touching(cfg, scene, surface, acc, wrist, q, touched, pinch, need, full=True)
            assert np.array_equal(full, want)
            quick = _touching(cfg, scene, surface, acc, wrist, q, touched, pinch, need)
            grasps = bool(want[thumb]) and want[:thumb].sum() >= need
            assert (quick is not None) == grasps
            if grasps:
                assert np.array_equal(quick, want)
            results.add(grasps)
    assert results == {True, False}


def test_pad_frames_rows_do_not_depend_on_their_batch(can_xml):
    """The sampler filters a directly placed fit at the pad centres computed for its whole IK
    batch: each row must be the one computed alone."""
    cfg, scene, _ = _context(can_xml)
    rng = np.random.default_rng(0)
    n_j = len(scene.hand.finger_joints)
    wrist = rng.uniform(-1, 1, (37, 6)) * np.array([0.05, 0.05, 0.05, 0.6, 0.6, 0.6])
    q = rng.uniform(-0.3, 1.2, (37, n_j))
    pads, normals = pad_frames(cfg.hand, wrist, q)
    for b in range(0, 37, 5):
        one, one_n = pad_frames(cfg.hand, wrist[b : b + 1], q[b : b + 1])
        assert np.array_equal(one[0], pads[b]) and np.array_equal(one_n[0], normals[b])
    assert len({round(float(x), 6) for x in pads[:, 0, 0]}) > 30  # the rows differ


@pytest.mark.parametrize("place_first", [False, True])
def test_grasp_place_first_orders_a_round_objects_fits(can_xml, place_first):
    """Around a round object a start pose's two fits are the curl closure then the placement,
    or with grasp_place_first the placement (the one the IK puts onto the surface) first."""
    from stages.contacts.grasp_sampler import _GraspJob, _start_pose_drawer

    cfg, scene, surface = _context(can_xml)
    cfg = ContactsConfig(grasp_place_first=place_first)
    job = _GraspJob(cfg, scene, surface, None, None, 16, min_rank(cfg, surface), 1)
    draw = _start_pose_drawer(job, item_rng(0, 0))
    fits, heap, rounds = [], [], 0
    for attempt in range(16):
        start = len(fits)
        draw(attempt, fits, heap)
        mine = fits[start:]
        if len(mine) != 2:  # a pinch: one placed fit
            assert len(mine) == 1 and mine[0][1]
            continue
        rounds += 1
        ranks = sorted((r, j) for r, j in heap if j >= start)
        first, second = (fits[j][1] for _, j in ranks)
        assert (first, second) == ((True, False) if place_first else (False, True))
    assert rounds >= 4


def test_a_chunk_draws_at_most_its_modes_tries_start_poses(can_xml, monkeypatch):
    """run_chunk's grasp samples draw at most grasp_tries start poses (the hold mode's:
    hold_tries), and samples whose fits keep failing use them all."""
    import collections

    import stages.contacts.grasp_sampler as sampler

    draws = collections.Counter()
    real = sampler._grasp_start_pose

    def counted(cfg, scene, surface, rng, axes):
        draws[id(rng)] += 1
        return real(cfg, scene, surface, rng, axes)

    monkeypatch.setattr(sampler, "_grasp_start_pose", counted)
    cfg = ContactsConfig(grasp_tries=3, hold_tries=5)
    for mode, tries in (("grasp", 3), ("hold", 5)):
        draws.clear()
        run_chunk(cfg, WorkItem("can_small", str(can_xml), mode, 0, 8, 0))
        assert len(draws) == 8 and max(draws.values()) == tries, (mode, draws)
