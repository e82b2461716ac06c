import dataclasses
import shutil

import numpy as np
import pytest

from pipeline.errors import ArtifactError, InputError
from stages.contacts.quality import epsilon_quality
from stages.contacts.table import read_contacts, read_meta, to_numpy
from stages.sim.hand_spec import HandSpecError
from stages.sim.surface import ObjectSurface
from tests.stages.contacts.conftest import run


def _sections(**contacts):
    base = {"modes": ["push", "grasp"], "push_samples": 12, "grasp_samples": 12, "chunk_size": 8}
    return {"decompose": {"objects": ["can_small"]}, "contacts": {**base, **contacts}}


def test_shards_and_chunking_do_not_change_the_table(decomposed, tmp_path):
    """Chunks of 8 (8 + 4 samples per mode) vs 3 shards in chunks of 11 (11 + 1): each mode's
    samples, grasps included, are solved in differently sized batches, one of them alone."""
    one, two = tmp_path / "one", tmp_path / "two"
    for d in (one, two):
        shutil.copytree(decomposed / "decompose", d / "decompose")
    run("contacts", one, _sections())
    run("contacts", two, _sections(num_shards=3, chunk_size=11))
    a = read_contacts(sorted((one / "contacts").glob("shard-*")))
    b = read_contacts(sorted((two / "contacts").glob("shard-*")))
    assert a.num_rows > 0
    assert a.equals(b)
    ids = to_numpy(a, "config_id")
    assert np.all(np.diff(ids) > 0) and ids.max() < 24
    meta = read_meta(next((one / "contacts").glob("shard-*")))
    assert meta["n_action"] == 28 and len(meta["action_layout"]) == 28
    q = to_numpy(a, "hand_q")
    assert q.shape == (a.num_rows, 28)
    np.testing.assert_allclose(q[:, 6:], to_numpy(a, "finger_q"))  # joint actuators: q = target
    # every accepted row meets the tolerances, measured independently of the stage
    contact = to_numpy(a, "in_contact")
    dist = to_numpy(a, "surface_distance")
    assert np.all(np.abs(dist[contact]) <= 2e-3 + 1e-9)
    assert np.all(to_numpy(a, "max_depth") <= 1e-3 + 1e-9)
    modes = to_numpy(a, "mode")
    assert set(modes) <= {"push", "grasp"}
    assert np.sum(modes == "grasp") >= 3 and np.sum(modes == "push") >= 3  # both compared
    assert np.all(contact[modes == "grasp", 4])  # the thumb touches in every grasp
    # force-closure quality, recomputed here from the stored contacts
    quality = to_numpy(a, "closure_quality")
    assert np.all(quality >= 0)
    surface = ObjectSurface(decomposed / "decompose/shard-00000/objects/can_small/object.xml")
    points, normals = to_numpy(a, "contact_point_obj"), to_numpy(a, "contact_normal_obj")
    for i in range(len(modes)):
        c = contact[i]
        expect = epsilon_quality(points[i, c], normals[i, c], 1.0, surface.com, surface.radius)
        assert quality[i] == pytest.approx(expect, abs=1e-12)
        assert (quality[i] > 0) <= (c.sum() >= 3)  # two point contacts never close


def test_hold_rows_come_after_every_other_row_and_leave_them_unchanged(decomposed, tmp_path):
    """Enabling the hold mode appends its rows (config_ids after all push and grasp samples)
    and changes no other row; its grasps oppose the thumb, held nearer its neutral posture."""
    from stages.contacts.config import ContactsConfig
    from stages.sim.hand_spec import load_hand_spec

    two, three = tmp_path / "two", tmp_path / "three"
    for d in (two, three):
        shutil.copytree(decomposed / "decompose", d / "decompose")
    small = {"push_samples": 4, "grasp_samples": 8, "chunk_size": 8}
    run("contacts", two, _sections(**small))
    run("contacts", three, _sections(**small, modes=["push", "grasp", "hold"], hold_samples=8))
    a = read_contacts(sorted((two / "contacts").glob("shard-*")))
    b = read_contacts(sorted((three / "contacts").glob("shard-*")))
    modes = to_numpy(b, "mode")
    hold = modes == "hold"
    assert b.slice(0, a.num_rows).equals(a)  # the push and grasp rows, bit for bit
    assert not hold[: a.num_rows].any() and hold[a.num_rows :].all() and hold.sum() >= 3
    ids = to_numpy(b, "config_id")
    assert ids[hold].min() >= 12 and ids[hold].max() < 20
    contact, normal = to_numpy(b, "in_contact"), to_numpy(b, "contact_normal_obj")
    for i in np.flatnonzero(hold):  # thumb and a finger touching, opposed (the grasp check)
        c = contact[i]
        assert c[4] and c[:4].any()
        fingers = normal[i, :4][c[:4]].mean(axis=0)
        assert normal[i, 4] @ fingers / np.linalg.norm(fingers) <= ContactsConfig().opposition
    spec = load_hand_spec("dexforge_right")
    thumb = spec.finger_joint_indices(spec.fingers[-1].name)
    neutral = spec.pose_vector("neutral")[thumb]
    q = to_numpy(b, "finger_q")[:, thumb]
    off = np.abs(q - neutral).mean(axis=1)
    assert off[hold].mean() < off[modes == "grasp"].mean()  # the held thumb


def test_plan_puts_the_late_modes_after_every_object(tmp_path):
    from stages.contacts.config import ContactsConfig
    from stages.contacts.stage import plan_items

    objects = {}
    for name in ("b", "a"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "object.xml").write_text("<mujoco/>")
        objects[name] = tmp_path / name
    cfg = ContactsConfig(
        modes=("push", "grasp", "hold"),
        push_samples=3,
        grasp_samples=2,
        hold_samples=4,
        chunk_size=3,
    )
    got = [(i.object_id, i.mode, i.start, i.stop, i.base) for i in plan_items(cfg, objects)]
    assert got == [
        ("a", "push", 0, 3, 0), ("a", "grasp", 0, 2, 3),
        ("b", "push", 0, 3, 5), ("b", "grasp", 0, 2, 8),
        ("a", "hold", 0, 3, 10), ("a", "hold", 3, 4, 10),
        ("b", "hold", 0, 3, 14), ("b", "hold", 3, 4, 14),
    ]  # fmt: skip
    early = dataclasses.replace(cfg, modes=("push", "grasp"))
    assert [(i.object_id, i.mode, i.base) for i in plan_items(early, objects)] == [
        (o, m, b) for o, m, _, _, b in got[:4]
    ]


def test_missing_decompose_artifact_is_a_clear_error(tmp_path):
    with pytest.raises((ArtifactError, InputError), match="decompose"):
        run("contacts", tmp_path, _sections())


def test_invalid_hand_spec_is_a_clear_error(decomposed, tmp_path):
    shutil.copytree(decomposed / "decompose", tmp_path / "decompose")
    with pytest.raises((HandSpecError, InputError), match="no hand 'nohand'"):
        run("contacts", tmp_path, _sections(hand="nohand"))
