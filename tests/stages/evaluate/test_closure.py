"""The pinch closure that DexMove's planners start after (CloseFirst)."""

import numpy as np
import pytest

from stages.evaluate.policies import CloseFirst
from stages.relocation.carry import CarryPlanner
from stages.relocation.harness import Chunk
from tests.stages.evaluate.test_placement import _scene

pytestmark = pytest.mark.slow


class _Recorder:
    """A planner that holds the hand where it is told and logs when it was asked."""

    def __init__(self, hand):
        self.hand = hand
        self.calls = []
        self.chunks = []

    def __call__(self, history, goal):
        self.calls.append(len(history))
        return Chunk(np.repeat(self.hand[None, 6:], 2, 0), np.repeat(self.hand[None, :6], 2, 0))


def _run(closer, frame, history_len):
    return [closer([frame] * n, np.zeros(3)) for n in history_len]


def _frame(sim, hand):
    sim.place(hand, 0.0)
    return sim.observe()


@pytest.mark.parametrize("close_frames", [4, 3])
def test_the_closure_holds_the_wrist_closes_the_fingers_and_hands_over(trained, close_frames):
    sim, _, hand = _scene(trained)
    inner = _Recorder(hand)
    closer = CloseFirst(inner, sim.scene, hand, 20.0, 2, 0.25, close_frames)
    obs = _frame(sim, hand)
    frames, used = [], 0
    while used < close_frames + 2:  # as the harness: a chunk is used up, then re-planned
        chunk = closer([obs] * (used + 1), np.zeros(3))
        for i in range(min(2, len(chunk.joints))):
            frames.append((chunk.wrist[i], chunk.joints[i]))
        used += min(2, len(chunk.joints))
    closed = CarryPlanner(sim.scene, hand, 20.0, 2, 0.25, close_frames).closed
    for k in range(close_frames):  # the wrist holds still, the fingers close linearly
        np.testing.assert_allclose(frames[k][0], hand[:6], atol=1e-9)
        a = (k + 1) / close_frames
        np.testing.assert_allclose(frames[k][1], hand[6:] + a * (closed - hand[6:]), atol=1e-9)
    assert np.linalg.norm(closed - hand[6:]) > 0.25  # several fingers closed 0.25 rad each
    assert inner.calls == [close_frames + 1]  # asked first at the hand-over frame
    starts = [s for s, _ in inner.chunks]
    assert starts == [0, 2][: len(starts)] and len(starts) == 2  # the closure's own chunks
    assert sum(len(c.joints) for _, c in inner.chunks) == close_frames


def test_no_closure_is_the_planner_from_the_first_frame(trained):
    sim, _, hand = _scene(trained)
    inner = _Recorder(hand)
    closer = CloseFirst(inner, sim.scene, hand, 20.0, 2, 0.25, 0)
    _run(closer, _frame(sim, hand), [1, 3])
    assert inner.calls == [1, 3] and inner.chunks == []
