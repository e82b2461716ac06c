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
