"""Weighted episode starts: DexMove-Policy's demonstrations' opening windows counted more.

A scripted demonstration opens with the pinch closure (the fingers close past the placement,
the wrist held, :class:`~stages.relocation.carry.CarryPlanner`) and only then carries; its
windows whose current frame is among the first few are a small share of the training windows
(one demonstration is ~40 frames, the synthesized pushes add their own openings, whose wrist
moves from the first frame). The learned chain has no scripted closure (evaluate's
``closed_loop``), so the policy must close by itself: :func:`weight_openings` repeats those
opening windows.
"""

from __future__ import annotations

import numpy as np

from stages.train.data import SequenceArrays

__all__ = ["weight_openings"]


def weight_openings(
    seq: SequenceArrays, demo_lengths: np.ndarray, history: int, frames: int, weight: int
) -> SequenceArrays:
    """``seq`` with every demonstration window whose current frame is among its
    demonstration's first ``frames`` frames repeated ``weight`` times in all (1: unchanged).

    Args:
        seq: windows after :func:`stages.train.demos.merge_demos` (the demonstrations' frames
            last, their windows marked episode -1).
        demo_lengths: frames per demonstration, in the order merged.  # (E,)
        history: H, the window's frames up to and including the current one.
        frames: opening frames per demonstration.
        weight: how often an opening window counts.
    """
    lengths = np.asarray(demo_lengths, np.int64)
    if weight <= 1 or frames <= 0 or len(lengths) == 0:
        return seq
    n_frames = len(next(iter(seq.frames.values())))
    starts = n_frames - lengths.sum() + np.cumsum(lengths) - lengths  # flat first frames
    demo = np.flatnonzero(seq.episode == -1)
    cur = seq.windows[demo, history - 1]  # flat index of each window's current frame
    first = starts[np.searchsorted(starts, cur, side="right") - 1]
    opening = demo[cur - first < frames]
    extra = np.repeat(opening, weight - 1)
    return SequenceArrays(
        seq.frames,
        np.concatenate([seq.windows, seq.windows[extra]]),
        np.concatenate([seq.episode, seq.episode[extra]]),
    )
