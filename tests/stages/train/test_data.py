import numpy as np
import pytest

from stages.train.data import DataError, goal_in_start_frame, window_indices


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


def test_goal_in_start_frame_rotates_into_the_start_pose():
    start = np.array([1.0, 2.0, np.pi / 2])
    goal = np.array([1.0, 3.0, np.pi / 2 + 0.3])
    rel = goal_in_start_frame(start, goal)[0]
    np.testing.assert_allclose(rel, [1.0, 0.0, 0.3], atol=1e-12)


def test_rotate_sample_turns_cloud_goal_and_wrist_rigidly():
    from scipy.spatial.transform import Rotation

    from stages.train.data import goal_offset, rotate_sample

    rng = np.random.default_rng(0)
    pts = rng.normal(size=(5, 3)).astype(np.float32)
    hand = np.r_[0.1, -0.05, 0.06, 0.3, -0.8, 1.2, rng.normal(size=4)].astype(np.float32)
    goal = goal_offset(np.zeros(3), np.array([0.05, 0.02, 0.1]))[0]
    centre, hand_pos = np.array([0.01, -0.02]), np.array([-0.15, 0.0, 0.52])
    p1, g1, h1 = rotate_sample(pts, goal, hand, 0.9, centre, hand_pos)
    rz = Rotation.from_euler("z", 0.9)
    np.testing.assert_allclose(
        p1[:, :2] - centre,
        rz.apply(np.column_stack([pts[:, :2] - centre, np.zeros(len(pts))]))[:, :2],
        atol=1e-6,
    )
    np.testing.assert_allclose(p1[:, 2], pts[:, 2])
    np.testing.assert_allclose(g1[:2], rz.apply([*goal[:2], 0])[:2], atol=1e-6)
    assert g1[2] == pytest.approx(goal[2])
    origin0, origin1 = hand_pos[:2] + hand[:2] - centre, hand_pos[:2] + h1[:2] - centre
    np.testing.assert_allclose(origin1, rz.apply([*origin0, 0])[:2], atol=1e-6)
    r0 = Rotation.from_euler("XYZ", hand[3:6]).as_matrix()
    r1 = Rotation.from_euler("XYZ", h1[3:6]).as_matrix()
    np.testing.assert_allclose(r1, rz.as_matrix() @ r0, atol=1e-5)
    np.testing.assert_array_equal(h1[6:], hand[6:])
