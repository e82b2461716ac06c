"""The collision repair pushes a hand that penetrates the object out of it."""

import numpy as np
import pytest

from pipeline.errors import ConfigError
from pipeline.schema import build_config
from stages.contacts.acceptance import Acceptor
from stages.contacts.config import ContactsConfig
from stages.contacts.repair import repair
from stages.sim.scene_config import scene_from_config
from stages.sim.surface import ObjectSurface


def _acceptor(xml):
    cfg = ContactsConfig()
    scene = scene_from_config(cfg, xml)
    return cfg, Acceptor(cfg, scene, ObjectSurface(xml))


def _closed_into(acc, depth_scale):
    """A hand pose whose fingers curl into the object (many penetrating contacts)."""
    sc = acc.scene
    spec = sc.hand
    wrist = np.zeros(6)
    lo, hi = acc.surface.bbox
    rest = sc.object_rest_pose[:3]
    wrist[:3] = rest + np.array([0.0, 0.0, (hi[2] - lo[2]) * depth_scale])
    m = acc.model
    rng = m.jnt_range[[m.joint(j).id for j in spec.finger_joints]]
    return wrist, rng[:, 0] + 0.6 * (rng[:, 1] - rng[:, 0])


def test_repair_clears_penetration(mug_xml):
    cfg, acc = _acceptor(mug_xml)
    wrist, q = _closed_into(acc, 0.8)
    contact = np.zeros(len(acc.scene.hand.fingers), dtype=bool)
    d = acc.set(wrist, q)
    before = min((d.contact[i].dist for i in range(d.ncon)), default=0.0)
    assert before < -2e-3  # a real penetration to clear
    target = d.site_xpos[acc.scene.pad_site_ids].copy()
    w, qq, steps = repair(acc, cfg, wrist, q, contact, target, -target, iters=40)
    d = acc.set(w, qq)
    hand = acc._geoms[0]
    after = [
        d.contact[i].dist
        for i in range(d.ncon)
        if hand[d.contact[i].geom[0]] or hand[d.contact[i].geom[1]]
    ]
    assert steps > 0
    assert min(after, default=0.0) > before / 4


@pytest.mark.parametrize("max_step", [None, 0.02])
def test_a_capped_repair_returns_the_full_repairs_iterate(mug_xml, max_step):
    """repair(iters=k) is the k-th step of the longer repair, bit for bit: a cap
    (repair_iters, grasp_repair_iters) only stops it earlier, it never steps elsewhere."""
    cfg, acc = _acceptor(mug_xml)
    wrist, q = _closed_into(acc, 0.8)
    contact = np.zeros(len(acc.scene.hand.fingers), dtype=bool)
    target = acc.set(wrist, q).site_xpos[acc.scene.pad_site_ids].copy()
    args = (contact, target, -target, max_step)
    chain = [(wrist, q)]  # single steps until the repair stops on its own
    for _ in range(6):
        w, qq, steps = repair(acc, cfg, *chain[-1], *args, iters=1)
        if steps == 0:
            break
        chain.append((w, qq))
    assert len(chain) >= 2  # it stepped
    for k in range(1, 7):
        wk, qk, steps_k = repair(acc, cfg, wrist, q, *args, iters=k)
        assert steps_k == min(k, len(chain) - 1)
        np.testing.assert_array_equal(wk, chain[steps_k][0])
        np.testing.assert_array_equal(qk, chain[steps_k][1])


def test_each_mode_repairs_with_its_own_iteration_limit(can_xml, monkeypatch):
    """run_chunk repairs push samples with repair_iters unbounded steps and grasp samples with
    grasp_repair_iters trust-region steps; 0 turns a mode's repair off."""
    import stages.contacts.chunk as chunk

    calls = []
    real = chunk.repair

    def spied(acc, cfg, wrist, q, contact, target, normal, max_step=None, iters=None):
        calls.append((max_step, iters))
        return real(acc, cfg, wrist, q, contact, target, normal, max_step, iters)

    monkeypatch.setattr(chunk, "repair", spied)
    for mode, want in (("push", (None, 3)), ("grasp", (0.02, 5))):
        cfg = ContactsConfig(repair_iters=3, grasp_repair_iters=5)
        calls.clear()
        chunk.run_chunk(cfg, chunk.WorkItem("can_small", str(can_xml), mode, 0, 8, 0))
        assert calls and set(calls) == {want}, (mode, calls)
        off = {"push": {"repair_iters": 0}, "grasp": {"grasp_repair_iters": 0}}[mode]
        calls.clear()
        chunk.run_chunk(
            ContactsConfig(**off), chunk.WorkItem("can_small", str(can_xml), mode, 0, 8, 0)
        )
        assert calls == [], mode


@pytest.mark.parametrize("key", ["repair_iters", "grasp_repair_iters"])
@pytest.mark.parametrize("value", [-1, 101])
def test_repair_iteration_limits_out_of_range_are_config_errors(key, value):
    with pytest.raises(ConfigError, match=rf"contacts\.{key}: {value} is out of range.*\[0, 100\]"):
        build_config(ContactsConfig, {key: value}, "contacts")
