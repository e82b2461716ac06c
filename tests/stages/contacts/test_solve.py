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
