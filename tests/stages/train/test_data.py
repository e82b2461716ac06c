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
