import numpy as np

from pipeline.registry import item_rng
from stages.contacts.acceptance import Acceptor
from stages.contacts.config import ContactsConfig
from stages.contacts.draw import sample_targets
from stages.contacts.solve import solve_samples
from stages.sim.scene_config import scene_from_config
from stages.sim.surface import ObjectSurface


def test_batched_and_mink_agree_on_identical_targets(can_xml):
    cfg = ContactsConfig(max_iters=100)
    scene = scene_from_config(cfg, can_xml)
    surface = ObjectSurface(can_xml)
    acc = Acceptor(cfg, scene, surface)
    samples = [
        sample_targets(cfg, "push", scene, surface, item_rng(1, i), acc.blocked) for i in range(6)
    ]
    batched = solve_samples(cfg, samples, "batched")
    mink = solve_samples(cfg, samples, "mink")
    # the same objective on the same targets: the same pad residuals (a few fall short of the
    # targets in both, where pad alignment and wrist regulariser compete with position)
    assert np.median(batched.residual) < 1e-3 and np.median(mink.residual) < 1e-3
    diff = np.abs(batched.residual - mink.residual)
    assert np.sum(diff < 2e-4) >= 5, diff
    assert np.all(batched.residual <= mink.residual + 1e-3)
    # and the non-optimised fingers keep their sampled joints in both
    for b, s in enumerate(samples):
        for f in np.flatnonzero(~s.contact):
            idx = scene.hand.finger_joint_indices(scene.hand.fingers[f].name)
            np.testing.assert_allclose(batched.q[b, idx], s.q[idx])
            np.testing.assert_allclose(mink.q[b, idx], s.q[idx])


def test_samples_are_deterministic(can_xml):
    cfg = ContactsConfig()
    scene = scene_from_config(cfg, can_xml)
    surface = ObjectSurface(can_xml)
    a = sample_targets(cfg, "grasp", scene, surface, item_rng(0, 5))
    b = sample_targets(cfg, "grasp", scene, surface, item_rng(0, 5))
    c = sample_targets(cfg, "grasp", scene, surface, item_rng(0, 6))
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert not np.allclose(a.wrist, c.wrist)


def test_batched_rows_do_not_depend_on_the_chunk(can_xml):
    """What chunking relies on: a sample's solution is bit for bit the same solved alone, in
    the whole chunk or in any split of it (grasp mode's iteration cap)."""
    cfg = ContactsConfig(ik_tol=1e-5).for_mode("grasp")  # tight: rows stop at different times
    scene = scene_from_config(cfg, can_xml)
    surface = ObjectSurface(can_xml)
    acc = Acceptor(cfg, scene, surface)
    samples = [
        sample_targets(cfg, "push", scene, surface, item_rng(3, i), acc.blocked) for i in range(12)
    ]
    whole = solve_samples(cfg, samples, "batched")
    assert len(set(whole.iterations.tolist())) >= 4 and whole.iterations.max() > 20
    for sizes in ([1] * 12, [2, 3, 7], [5, 1, 6], [11, 1]):
        bounds = np.cumsum([0, *sizes])
        splits = zip(bounds[:-1], bounds[1:], strict=True)
        parts = [solve_samples(cfg, samples[a:b], "batched") for a, b in splits]
        for field, want in zip(whole._fields, whole, strict=True):
            got = np.concatenate([getattr(p, field) for p in parts])
            assert np.array_equal(got, want), (field, sizes)


def test_thumb_posture_weight_applies_to_the_thumb_joints_only():
    from stages.ik.hand import ik_problem

    cfg = ContactsConfig()
    p = ik_problem(cfg.hand, (0, 4), 0.02, 0.5, 0.02, 0.002, 3e-4, 0.02)
    adr = p.model.jnt_qposadr
    names = [p.model.joint(int(np.flatnonzero(adr == a)[0])).name for a in p.qpos_indices]
    w = dict(zip(names, p.posture_weights, strict=True))
    thumb = [n for n in names if n.startswith("TH")]
    index = [n for n in names if n.startswith("FF")]
    assert thumb and index
    assert all(w[n] == 0.02 for n in thumb) and all(w[n] == 3e-4 for n in index)
    # only the grasp fits around round objects hold the thumb (stages.contacts.sampling)
    assert cfg.for_mode("grasp").thumb_posture_weight == cfg.thumb_posture_weight


def _grasp_fits(cfg, can_xml, n):
    """``n`` grasp-sampler fits (start poses, pads a standoff off the surface) of the can."""
    from stages.contacts.grasp import STANDOFF
    from stages.contacts.sample import Sample
    from stages.contacts.sampling import _flat_axes, _grasp_start_pose

    scene = scene_from_config(cfg, can_xml)
    surface = ObjectSurface(can_xml)
    axes = _flat_axes(surface)
    fits = []
    for i in range(n):
        wrist, q, placed, point, normal, _ = _grasp_start_pose(
            cfg, scene, surface, item_rng(11, i), axes
        )
        goal = point + STANDOFF * normal + scene.object_rest_pose[:3]
        fits.append(Sample(wrist, q, placed, goal, normal))
    return fits


def test_grasp_fits_stop_stalling_sooner_and_only_they_do(can_xml):
    """The sampler's fits use fit_stall_rel / fit_stall_window; at their defaults (the
    solver's 0.01 over 5) they are bit for bit the plain solve of the grasp mode (what every
    other solve, the sampled grasps' final one included, uses); a looser stall stops stalled
    fits sooner, and its rows stay independent of their batch (the chunking relies on it)."""
    from stages.contacts.solve import solve_grasp_fits

    fits = _grasp_fits(ContactsConfig(), can_xml, 10)
    free = np.zeros(len(fits), dtype=bool)
    plain = solve_samples(ContactsConfig().for_mode("grasp"), fits)
    for want, got in zip(plain, solve_grasp_fits(ContactsConfig(), fits, free), strict=True):
        assert np.array_equal(want, got)
    cfg = ContactsConfig(fit_stall_rel=0.03, fit_stall_window=3)
    quick = solve_grasp_fits(cfg, fits, free)
    assert quick.iterations.sum() < plain.iterations.sum()
    assert np.all(quick.iterations <= plain.iterations + cfg.fit_stall_window)
    for k in (0, 3, 7):
        alone = solve_grasp_fits(cfg, fits[k : k + 1], free[k : k + 1])
        for field, want in zip(quick, alone, strict=True):
            assert np.array_equal(field[k : k + 1], want)
