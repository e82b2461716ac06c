import numpy as np

from pipeline.registry import item_rng
from stages.contacts.acceptance import Acceptor
from stages.contacts.config import ContactsConfig
from stages.contacts.draw import sample_targets
from stages.contacts.solve import solve_samples
from stages.sim.scene_config import scene_from_config
from stages.sim.surface import ObjectSurface


def _setup(can_xml):
    cfg = ContactsConfig()
    scene = scene_from_config(cfg, can_xml)
    surface = ObjectSurface(can_xml)
    return cfg, scene, surface, Acceptor(cfg, scene, surface)


def test_surface_nearest_point_on_the_can(can_xml):
    surface = ObjectSurface(can_xml)
    near = surface.nearest(np.array([[0.1, 0.0, 0.0], [0.0, 0.0, 0.0]]))
    np.testing.assert_allclose(near.point[0], [0.033, 0, 0], atol=1e-3)
    np.testing.assert_allclose(near.normal[0], [1, 0, 0], atol=1e-6)
    assert abs(near.distance[0] - 0.067) < 1e-3 and near.distance[1] < -0.03


def test_penetrating_configurations_are_rejected(can_xml):
    cfg, scene, surface, acc = _setup(can_xml)
    spec = scene.hand
    q = spec.pose_vector("open")
    contact = np.zeros(5, dtype=bool)
    normals = np.zeros((5, 3))
    # wrist lowered so the palm is 3 cm inside the table
    sunk = np.array([0.0, 0.4, -0.13, 0, 0, 0])
    reason, _ = acc.check("push", sunk, q, contact, normals)
    assert reason == "table_penetration"
    # the open hand driven through the can, palm above the table
    through = np.array([0.13, 0.0, -0.05, 0, 0, 0])
    reason, _ = acc.check("push", through, q, contact, normals)
    assert reason == "object_penetration"
    # far away in free space: nothing to penetrate, but the pads do not touch
    free = np.array([0.0, 0.3, 0.1, 0, 0, 0])
    assert acc.check("push", free, q, contact, normals)[0] is None
    contact[1] = True
    assert acc.check("push", free, q, contact, normals)[0] == "pad_off_surface"


def test_accepted_samples_touch_and_modes_have_their_geometry(can_xml):
    cfg, scene, surface, acc = _setup(can_xml)
    for mode in ("push", "grasp"):
        samples = [
            sample_targets(cfg, mode, scene, surface, item_rng(3, i), acc.blocked)
            for i in range(24)
        ]
        sol = solve_samples(cfg, samples)
        accepted = 0
        for b, s in enumerate(samples):
            reason, info = acc.check(mode, sol.wrist[b], sol.q[b], s.contact, s.normal)
            if reason is not None:
                continue
            accepted += 1
            assert np.all(np.abs(info.distance[s.contact]) <= cfg.pad_tolerance)
            assert np.all(info.distance[~s.contact] >= cfg.clearance)
            if mode == "grasp":
                fingers = s.contact.copy()
                fingers[4] = False
                assert s.contact[4] and fingers.any()
                mean = info.normal[fingers].mean(axis=0)
                assert info.normal[4] @ mean / np.linalg.norm(mean) <= cfg.opposition
            else:
                assert np.all(info.normal[s.contact, 2] <= 0.7)  # on the side
        assert accepted >= 2, mode


def _collision_one_by_one(acc, d, contact):
    """The collision classification contact by contact, as the module docstring states it."""
    hand, obj, _, pads, _ = acc._geoms
    allowed = set(pads[contact].tolist())
    found, depth = set(), 0.0
    for i in range(d.ncon):
        g1, g2 = (int(g) for g in d.contact.geom[i])
        dist = float(d.contact.dist[i])
        if hand[g1] and hand[g2]:
            found |= {"self_collision"} if dist < -1e-5 else set()
        elif hand[g1] or hand[g2]:
            mine, other = (g1, g2) if hand[g1] else (g2, g1)
            if obj[other] and mine in allowed:
                found |= {"pad_too_deep"} if -dist > acc.cfg.pad_depth else set()
                continue
            depth = max(depth, -dist)
            if -dist > acc.cfg.penetration_tolerance:
                found.add("object_penetration" if obj[other] else "table_penetration")
    order = ("self_collision", "table_penetration", "pad_too_deep", "object_penetration")
    return next((r for r in order if r in found), None), depth


def test_collision_reasons_and_depth_match_the_contact_by_contact_rule(mug_xml):
    """The array classification of the hand's contacts gives the earliest reason and the
    deepest non-pad penetration of the per-contact rule, bit for bit, on poses that hit
    every reason (fingers curled into the mug, the hand sunk into the table)."""
    cfg = ContactsConfig()
    scene = scene_from_config(cfg, mug_xml)
    acc = Acceptor(cfg, scene, ObjectSurface(mug_xml))
    m, spec = acc.model, scene.hand
    rng = np.random.default_rng(0)
    lim = m.jnt_range[[m.joint(j).id for j in spec.finger_joints]]
    # wrist poses around: sunk in the table, through the object, in free space
    bases = np.array([[0.0, 0.4, -0.13], [0.13, 0.0, -0.05], [0.0, 0.3, 0.1]])
    seen = set()
    for i in range(150):
        wrist = np.zeros(6)
        wrist[:3] = bases[i % 3] + rng.uniform(-0.04, 0.04, 3)
        wrist[3:] = rng.uniform(-0.3, 0.3, 3)
        q = lim[:, 0] + rng.uniform(0, 1, len(lim)) * (lim[:, 1] - lim[:, 0])
        contact = rng.uniform(size=len(spec.fingers)) < 0.5
        d = acc.set(wrist, q)
        got = acc._collision(d, contact)
        want = _collision_one_by_one(acc, d, contact)
        assert got[0] == want[0] and got[1] == want[1] and isinstance(got[1], float)
        seen.add(got[0])
    assert {None, "self_collision", "table_penetration", "object_penetration"} <= seen, seen
