import numpy as np
import pytest

from stages.train.data import (
    ContactSampling,
    DataError,
    contact_arrays,
    push_goal,
    window_indices,
)


def test_windows_stay_inside_their_episode_and_clamp_at_the_ends():
    lengths = [3, 1, 5]
    w, ep = window_indices(lengths, history=2, future=3)
    assert w.shape == (2 + 0 + 4, 5)  # T - 1 positions per episode; a 1-frame episode has none
    starts = np.cumsum(lengths) - lengths
    for row, e in zip(w, ep, strict=True):
        lo, hi = starts[e], starts[e] + lengths[e] - 1
        assert lo <= row.min() and row.max() <= hi
        assert np.all(np.diff(row) >= 0) and np.all(np.diff(row) <= 1)
    # first window of episode 0: frames [0, 0 | 1, 2, 2] (padded before and after)
    assert w[0].tolist() == [0, 0, 1, 2, 2]
    # first window of the 5-frame episode starts at flat frame 4
    assert w[ep == 2][0].tolist() == [4, 4, 5, 6, 7]


def test_windows_reject_bad_sizes():
    with pytest.raises(DataError, match="history and future"):
        window_indices([4], history=0, future=2)


def test_push_goal_moves_along_the_mean_inward_normal_at_the_same_yaw():
    yaw = 0.5
    pose = np.array([0.1, -0.2, 0.05, np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])
    normals = np.zeros((5, 3))
    normals[:, 0] = 1.0  # outward +x of the object frame on every pad
    normals[4] = [0.0, 0.0, 1.0]  # a pad not in contact, on the top face: ignored
    contact = np.array([True, True, False, False, False])
    goal = push_goal(pose, contact, normals, 0.08)
    inward = -np.array([np.cos(yaw), np.sin(yaw)])  # object-frame -x, in world axes
    np.testing.assert_allclose(goal[:2], pose[:2] + 0.08 * inward, atol=1e-12)
    assert goal[2] == pytest.approx(yaw)
    assert push_goal(pose, np.zeros(5, bool), normals, 0.08) is None


@pytest.mark.slow
def test_contact_arrays_add_unsynthesized_push_configs_outside_heldout(upstream):
    from stages.contacts.reader import read_contacts, to_numpy
    from stages.decompose.reader import object_dirs

    synth = sorted((upstream / "synthesize").glob("shard-*"))
    cont = sorted((upstream / "contacts").glob("shard-*"))
    objects = object_dirs(sorted((upstream / "decompose").glob("shard-*")))
    args = (synth, cont, objects, ("box",))
    old = contact_arrays(*args, ContactSampling(16, 0.7))
    new = contact_arrays(*args, ContactSampling(16, 0.7, all_push_configs=True, push_distance=0.07))
    n = len(old.config_id)
    assert old.synthesized.all() and new.synthesized[:n].all()
    for a, b in zip(old, new, strict=True):  # the synthesized samples are unchanged
        np.testing.assert_array_equal(a, b[:n])
    table = read_contacts(cont)
    owner = dict(zip(to_numpy(table, "config_id"), to_numpy(table, "object_id"), strict=True))
    mode = dict(zip(to_numpy(table, "config_id"), to_numpy(table, "mode"), strict=True))
    push = {c for c, o in owner.items() if mode[c] == "push" and o != "box"}
    assert len(new.config_id) > n, "no unsynthesized push configs in the tiny artifact"
    assert set(new.config_id) == push and len(set(new.config_id)) == len(new.config_id)
    added = ~new.synthesized
    np.testing.assert_allclose(np.linalg.norm(new.goal[added, :2], axis=1), 0.07, rtol=1e-5)
    np.testing.assert_array_equal(new.goal[added, 2], 0.0)
    for c, pts in zip(new.config_id[added], new.points[added], strict=True):
        same = old.points[[owner[i] == owner[c] for i in old.config_id]]
        if len(same):  # the same cloud as the object's synthesized samples
            np.testing.assert_array_equal(pts, same[0])
    with pytest.raises(DataError, match="no push configurations"):
        contact_arrays(
            synth,
            cont,
            objects,
            ("box", "can_small", "book"),
            ContactSampling(16, 0.7, all_push_configs=True),
        )


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"rotations": 0}, "rotations must be >= 1"),
        ({"rotations": 2}, "needs hand_pos"),
        ({"push_distance": 0.0}, "push_distance must be > 0"),
    ],
)
def test_contact_sampling_rejects_bad_options_before_reading_anything(kw, match):
    with pytest.raises(DataError, match=match):
        ContactSampling(16, 0.7, **kw)
    assert ContactSampling(16, 0.7, rotations=2, hand_pos=np.zeros(3)).rotations == 2
