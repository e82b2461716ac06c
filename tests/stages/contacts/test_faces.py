import numpy as np
import pytest

from pipeline.registry import item_rng
from stages.contacts.config import ContactsConfig, scene_from_config
from stages.contacts.faces import flat_axes
from stages.contacts.sampling import sample_targets
from stages.contacts.surface import ObjectSurface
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


def test_face_grasps_oppose_thumb_and_spread_fingers(book_xml):
    cfg = ContactsConfig()
    scene = scene_from_config(cfg, book_xml)
    surface = ObjectSurface(book_xml)
    table_z = scene.object_rest_pose[2] + surface.bbox[0][2]
    for i in range(12):
        s = sample_targets(cfg, "grasp", scene, surface, item_rng(2, i))
        fingers = np.flatnonzero(s.contact[:4])
        assert s.contact[4] and 1 <= len(fingers) <= 4
        for f in fingers:  # opposite faces
            assert s.normal[4] @ s.normal[f] < -0.9
        pts = s.target[fingers]
        gaps = np.linalg.norm(pts[:, None] - pts[None], axis=-1)[np.triu_indices(len(pts), 1)]
        assert np.all(gaps > 0.015)  # neighbouring pads apart
        assert np.all(s.target[s.contact, 2] > table_z + 0.005)  # pads above the table
