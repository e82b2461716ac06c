"""The collision repair pushes a hand that penetrates the object out of it."""

import numpy as np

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
