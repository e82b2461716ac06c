import numpy as np
import pytest

from pipeline.registry import item_rng
from stages.contacts.acceptance import Acceptor
from stages.contacts.config import ContactsConfig
from stages.contacts.draw import sample_targets
from stages.contacts.faces import flat_axes
from stages.contacts.grasp import squeezable
from stages.sim.scene_config import scene_from_config
from stages.sim.surface import ObjectSurface
from tests.stages.contacts.conftest import run


@pytest.fixture(scope="module")
def book_xml(tmp_path_factory):
    data = tmp_path_factory.mktemp("book_data")
    run("decompose", data, {"decompose": {"objects": ["book"]}})
    return next((data / "decompose").glob("shard-*/objects/book/object.xml"))


def test_flat_axes_find_the_book_faces_not_the_can(book_xml, can_xml):
    assert flat_axes(ObjectSurface(can_xml)) == []
    axes = flat_axes(ObjectSurface(book_xml))
    assert (1, 1.0) in axes and (1, -1.0) in axes  # 89 mm across y fits the hand; z is vertical
    assert all(axis in (0, 1) for axis, _ in axes)


@pytest.mark.parametrize("name", ["ball", "can"])
def test_grasp_samples_oppose_the_thumb_on_side_walls(name, ball_xml, can_xml):
    xml = {"ball": ball_xml, "can": can_xml}[name]
    cfg = ContactsConfig()
    scene = scene_from_config(cfg, xml)
    surface = ObjectSurface(xml)
    acc = Acceptor(cfg, scene, surface)
    obj_pos = scene.object_rest_pose[:3]
    table_z = obj_pos[2] + surface.bbox[0][2]
    opposed, fingers_placed = 0, 0
    for i in range(6):
        s = sample_targets(cfg, "grasp", scene, surface, item_rng(2, i), acc.blocked, acceptor=acc)
        fingers = np.flatnonzero(s.contact[:4])
        assert s.contact[4] and len(fingers) <= cfg.grasp_fingers[1]
        assert np.all(s.target[s.contact, 2] > table_z + 0.005)  # pads above the table
        normal = surface.nearest(s.target - obj_pos).normal  # the surface's own normals
        if len(fingers):
            assert squeezable(normal[s.contact]).all()  # side walls, not the top
            mean = normal[fingers].mean(axis=0)
            opposed += normal[4] @ mean / np.linalg.norm(mean) < -0.5
            fingers_placed += len(fingers)
        # the fingers that do not touch are clear of the object (fitted off it, or open)
        acc.set(s.wrist, s.q)
        for f in np.flatnonzero(~s.contact):
            assert acc.pad_distance(f)[0] >= cfg.clearance
    assert opposed >= 3, opposed
    if name == "ball":  # the fitted hand closes every finger on a ball
        assert fingers_placed >= 4 * 4, fingers_placed


def _closing_room(scene, q, finger):
    """How far (in path units of neutral - open) a finger can close from q before a limit."""
    spec = scene.hand
    idx = spec.finger_joint_indices(spec.fingers[finger].name)
    ids = [scene.model.joint(spec.finger_joints[i]).id for i in idx]
    lo, hi = scene.model.jnt_range[ids].T
    curl = (spec.pose_vector("neutral") - spec.pose_vector("open"))[idx]
    room = np.where(curl > 0, (hi - q[idx]) / np.where(curl > 0, curl, 1.0), np.inf)
    room = np.where(curl < 0, (lo - q[idx]) / np.where(curl < 0, curl, -1.0), room)
    return float(room.min())


@pytest.mark.parametrize("name", ["ball", "can"])
def test_a_thumb_posture_weight_keeps_the_grasping_thumb_free_to_squeeze(name, ball_xml, can_xml):
    """With the default (near-zero) weight the IK leaves the thumb's opposition joint at its
    limit; with a held thumb (the hold mode's hold_thumb_posture_weight, with its hold_tries
    start poses for the held fits) the thumb can still close past contact."""
    xml = {"ball": ball_xml, "can": can_xml}[name]
    rooms = {}
    for w in (3e-4, 0.02):
        cfg = ContactsConfig(hold_thumb_posture_weight=w)
        scene = scene_from_config(cfg, xml)
        surface = ObjectSurface(xml)
        acc = Acceptor(cfg, scene, surface)
        rooms[w] = []
        for i in range(6):
            rng = item_rng(2, i)
            s = sample_targets(cfg, "hold", scene, surface, rng, acc.blocked, acceptor=acc)
            assert s.contact[4] and s.contact[:4].any()
            rooms[w].append(_closing_room(scene, s.q, 4))
    assert min(rooms[0.02]) > 0.2, rooms
    assert np.median(rooms[3e-4]) < 0.05, rooms
