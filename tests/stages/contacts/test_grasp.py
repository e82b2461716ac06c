import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pipeline.registry import item_rng
from stages.contacts.acceptance import Acceptor
from stages.contacts.config import ContactsConfig
from stages.contacts.grasp import (
    FLAT_PITCH,
    PINCH_UP,
    PITCH,
    closed_pose,
    fit_pose,
    grasp_site,
    site_targets,
    squeezable,
)
from stages.ik.hand import hand_scene
from stages.sim.scene_config import scene_from_config
from stages.sim.surface import ObjectSurface
from tests.stages.contacts.conftest import run


def test_fit_pose_recovers_a_rigid_transform_and_keeps_the_palm_down():
    rng = np.random.default_rng(0)
    local = rng.normal(0.0, 0.05, size=(5, 3))
    local[:, 2] = -0.047  # coplanar, like the pads of a hand
    rot = Rotation.from_euler("z", 0.7).as_matrix()
    pos = np.array([0.1, -0.2, 0.45])
    r, p = fit_pose(local, local @ rot.T + pos)
    np.testing.assert_allclose(r, rot, atol=1e-9)
    np.testing.assert_allclose(p, pos, atol=1e-9)
    assert np.linalg.det(r) > 0.999


def test_squeezable_walls_and_closed_pose_within_limits():
    n = np.array([[1.0, 0, 0], [0, 0, 1.0], [0.8, 0, -0.6], [0.95, 0, 0.3]])
    np.testing.assert_array_equal(squeezable(n), [True, False, False, False])
    np.testing.assert_array_equal(squeezable(n, PINCH_UP), [True, False, False, True])  # shoulders
    scene = hand_scene("dexforge_right")
    spec, m = scene.hand, scene.model
    limits = m.jnt_range[[m.joint(j).id for j in spec.finger_joints]]
    closed = closed_pose(spec, limits)
    assert np.all(closed >= limits[:, 0]) and np.all(closed <= limits[:, 1])
    flexion = closed - spec.pose_vector("neutral")
    assert flexion.max() > 0.3  # beyond neutral: the closure curls the fingers on


def test_can_sites_put_thumb_and_fingers_on_opposite_walls(can_xml):
    surface = ObjectSurface(can_xml)
    lo, hi = surface.bbox
    for i in range(6):
        site = grasp_site(surface, item_rng(1, i), [])
        assert not site.rim and abs(site.a[2]) < 1e-12
        assert lo[2] < site.centre[2] < hi[2]
        across = np.cross(site.a, [0.0, 0.0, 1.0])
        point, normal = site_targets(surface, site, across, np.array([0.03, 0.01, -0.01, -0.03]))
        assert normal[4] @ site.a > 0.8  # thumb on the +a wall, facing out
        assert np.all(normal[:4] @ site.a < -0.3)  # fingers on the -a wall
        lateral = (point[:4] - site.centre) @ across
        assert np.all(np.diff(lateral) < 0)  # in the hand's order across the fingers
        assert np.all(np.abs(surface.nearest(point).distance) < 1e-3)  # on the surface
        # fanned around the round can about PITCH apart (chords of the arc at the pads)
        gaps = np.linalg.norm(np.diff(point[:4], axis=0), axis=1)
        assert np.all(gaps > 0.6 * PITCH) and np.all(gaps < PITCH), gaps
        # a pinch (index and middle only) puts them side by side along parallel rays
        placed = np.array([True, True, False, False])
        point, normal = site_targets(
            surface, site, across, np.array([0.03, 0.01, -0.01, -0.03]), placed
        )
        np.testing.assert_allclose(
            (point[:2] - site.centre) @ across, [FLAT_PITCH / 2, -FLAT_PITCH / 2], atol=1e-3
        )


def test_first_touch_stops_a_closing_finger_at_the_surface(can_xml):
    cfg = ContactsConfig()
    scene = scene_from_config(cfg, can_xml)
    surface = ObjectSurface(can_xml)
    acc = Acceptor(cfg, scene, surface)
    spec, m = scene.hand, scene.model
    closed = closed_pose(spec, m.jnt_range[[m.joint(j).id for j in spec.finger_joints]])
    open_q = spec.pose_vector("open")
    touched = 0
    from stages.contacts.sampling import _flat_axes, _grasp_start_pose

    for i in range(4):
        wrist = _grasp_start_pose(cfg, scene, surface, item_rng(4, i), _flat_axes(surface))[0]
        for f in range(len(spec.fingers)):
            t, _ = acc.first_touch(wrist, open_q, f, closed)
            if t >= 1.0:
                continue
            touched += 1
            idx = spec.finger_joint_indices(spec.fingers[f].name)
            for frac, clear in ((t, True), (min(1.0, t + 0.1), False)):
                q = open_q.copy()
                q[idx] += frac * (closed[idx] - open_q[idx])
                d = acc.set(wrist, q)
                hit = any(
                    c.dist < 0
                    and acc._geom_finger[
                        c.geom[0] if acc._geom_finger[c.geom[0]] == f else c.geom[1]
                    ]
                    == f
                    for c in d.contact[: d.ncon]
                )
                assert hit != clear
    assert touched >= 4


@pytest.fixture(scope="module")
def stick_xml(tmp_path_factory):
    from tests.stages.contacts.conftest import run

    data = tmp_path_factory.mktemp("stick_data")
    run("decompose", data, {"decompose": {"objects": ["stick"]}})
    return next((data / "decompose").glob("shard-*/objects/stick/object.xml"))


@pytest.mark.parametrize("thumb_w", [None, 0.02])  # a held thumb must not reach the pinch's fit
def test_a_stick_pinch_takes_two_fingers_straddling_the_thumb(stick_xml, thumb_w):
    # a thumb and one finger let a lifted stick pivot out (issue 4): an accepted pinch has the
    # index and middle finger on the far side, one on each side of the thumb along the stick
    from stages.contacts.chunk import WorkItem, run_chunk

    cfg = ContactsConfig(**({} if thumb_w is None else {"grasp_thumb_posture_weight": thumb_w}))
    res = run_chunk(cfg, WorkItem("stick", str(stick_xml), "grasp", 0, 12, 0))
    rows = res.rows
    assert len(rows["config_id"]) >= 2, res.rejected
    for contact, point, normal in zip(
        rows["in_contact"], rows["contact_point_obj"], rows["contact_normal_obj"], strict=True
    ):
        assert contact.tolist() == [True, True, False, False, True]
        x = point[:, 0]  # the stick lies along x
        assert min(x[0], x[1]) < x[4] < max(x[0], x[1])
        assert np.sign(normal[0, 1]) == np.sign(normal[1, 1]) == -np.sign(normal[4, 1])


@pytest.fixture(scope="module")
def box_xml(tmp_path_factory):
    from tests.stages.contacts.conftest import run

    data = tmp_path_factory.mktemp("box_data")
    run("decompose", data, {"decompose": {"objects": ["box"]}})
    return next((data / "decompose").glob("shard-*/objects/box/object.xml"))


@pytest.mark.parametrize("thumb_w", [None, 0.02])  # a held thumb must not reach a flat fit
def test_flat_faces_are_grasped_with_pads_inside_their_tactile_grid(box_xml, thumb_w):
    # a finger curling onto a flat face touches it with its pad's tip edge, outside the
    # tactile grid (the box had no accepted grasp that way); placing the pads by the IK does
    from stages.contacts.chunk import WorkItem, run_chunk

    cfg = ContactsConfig(**({} if thumb_w is None else {"grasp_thumb_posture_weight": thumb_w}))
    res = run_chunk(cfg, WorkItem("box", str(box_xml), "grasp", 0, 16, 0))
    rows = res.rows
    assert len(rows["config_id"]) >= 4, res.rejected
    hx, hy = hand_scene(cfg.hand).hand.pad.half_size
    for contact, uv, dist, normal in zip(
        rows["in_contact"],
        rows["pad_uv"],
        rows["surface_distance"],
        rows["contact_normal_obj"],
        strict=True,
    ):
        assert contact[4] and contact[:4].any()
        assert np.all(np.abs(uv[contact]) <= np.array([hx, hy]) + 1e-3)
        assert np.all(np.abs(dist[contact]) <= cfg.pad_tolerance + 1e-9)
        # thumb and fingers on the two opposite faces of the box's thin axis (x)
        assert normal[4, 0] * normal[contact[:4].argmax(), 0] < -0.9


def test_on_pad_rejects_a_pad_pressed_deeper_than_the_pad_depth(ball_xml):
    cfg = ContactsConfig()
    scene = scene_from_config(cfg, ball_xml)
    acc = Acceptor(cfg, scene, ObjectSurface(ball_xml))
    res = None
    from stages.contacts.chunk import WorkItem, run_chunk

    res = run_chunk(cfg, WorkItem("ball", str(ball_xml), "grasp", 0, 4, 0))
    wrist, q = res.rows["hand_q"][0][:6], res.rows["finger_q"][0]
    acc.set(wrist, q)
    thumb = 4
    assert acc.on_pad(thumb)
    # push the whole hand toward the ball along the thumb pad's normal until it is too deep
    d = acc.data
    n = d.site_xmat[scene.pad_site_ids[thumb]].reshape(3, 3)[:, 2]
    for depth in np.linspace(0.0, 0.01, 41):
        acc.set(wrist + np.concatenate([depth * n, np.zeros(3)]), q)
        dist, _ = acc.pad_distance(thumb)
        if dist < -cfg.pad_depth - 5e-4:
            assert not acc.on_pad(thumb)
            break
    else:
        raise AssertionError("the thumb pad never got deeper than the pad depth")


@pytest.fixture(scope="module")
def can_large_xml(tmp_path_factory):
    data = tmp_path_factory.mktemp("can_large_data")
    run("decompose", data, {"decompose": {"objects": ["can_large"]}})
    return next((data / "decompose").glob("shard-*/objects/can_large/object.xml"))


def test_a_held_thumb_falls_back_to_the_free_thumb_across_a_wide_can(can_large_xml):
    # across the 102 mm can a thumb held near neutral collides with the fingers or presses a
    # pad too deep (0 of 48 accepted without the fallback, against 12 with a free thumb)
    from stages.contacts.chunk import WorkItem, run_chunk

    item = WorkItem("can_large", str(can_large_xml), "grasp", 0, 16, 0)
    held = run_chunk(ContactsConfig(grasp_thumb_posture_weight=0.02), item)
    free = run_chunk(ContactsConfig(grasp_thumb_posture_weight=3e-4), item)
    n_held, n_free = len(held.rows["config_id"]), len(free.rows["config_id"])
    assert n_free >= 3, free.rejected
    assert n_held >= n_free - 1, (held.rejected, free.rejected)
