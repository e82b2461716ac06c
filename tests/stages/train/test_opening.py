"""Weighted episode starts of DexMove-Policy's demonstrations."""

import numpy as np

from stages.train.data import SequenceArrays, window_indices
from stages.train.opening import weight_openings


def _seq(push_lengths, demo_lengths, history=2, future=2):
    w0, e0 = window_indices(push_lengths, history, future)
    wd, _ = window_indices(demo_lengths, history, future)
    n0 = int(sum(push_lengths))
    frames = {"x": np.arange(n0 + int(sum(demo_lengths)), dtype=np.float32)}
    return SequenceArrays(
        frames,
        np.concatenate([w0, wd + n0]),
        np.concatenate([e0, np.full(len(wd), -1)]),
    )


def test_only_the_demonstrations_opening_windows_are_repeated():
    seq = _seq([5, 6], [7, 9])
    out = weight_openings(seq, np.array([7, 9]), history=2, frames=3, weight=4)
    n0 = 11
    cur = out.windows[:, 1]
    extra = out.windows[len(seq.windows) :, 1]
    # demonstration 0 starts at flat frame 11, demonstration 1 at 18: frames 0, 1, 2 of each
    assert sorted(set(extra.tolist())) == [n0, n0 + 1, n0 + 2, n0 + 7, n0 + 8, n0 + 9]
    assert len(extra) == 3 * 6 and np.all(out.episode[len(seq.windows) :] == -1)
    assert np.sum(cur == n0) == 4 and np.sum(cur == n0 + 3) == 1  # weight 4 vs once
    assert np.sum(cur == 0) == 1  # a synthesized push's opening is not weighted
    same = weight_openings(seq, np.array([7, 9]), history=2, frames=3, weight=1)
    assert same is seq
