"""The shared planar wrist tracking of the scripted controllers."""

from types import SimpleNamespace

import numpy as np

from stages.relocation.tracking import WristTracker


def _tracker(**kw):
    scene = SimpleNamespace(hand_pos=np.array([0.0, 0.0, 0.5]))
    hand = np.array([0.1, 0.0, 0.0, 0.0, 0.0, 0.0])  # wrist 10 cm from the object at (0, 0)
    args = {"fps": 10.0, "speed": 0.15, "turn_rate": 1.5, "gain": 4.0, **kw}
    return WristTracker(scene, hand, **args)


def test_at_the_goal_the_wrist_stays():
    t = _tracker()
    t.advance(np.zeros(3), np.zeros(3))
    np.testing.assert_array_equal(t.wrist(), [0.1, 0, 0, 0, 0, 0])


def test_a_yaw_error_turns_the_wrist_about_the_object_at_most_the_turn_rate():
    t = _tracker()
    t.advance(np.zeros(3), np.array([0.0, 0.0, 1.0]))
    w = t.wrist()
    assert np.isclose(np.hypot(w[0], w[1]), 0.1)  # the same distance from the object's axis
    assert np.isclose(np.arctan2(w[1], w[0]), 0.15) and np.isclose(w[5], 0.15)  # 1.5 rad/s
    # the object followed the turn; 0.01 rad left: proportional
    t.advance(np.array([0.0, 0.0, 0.15]), np.array([0.0, 0.0, 0.16]))
    assert np.isclose(t.wrist()[5], 0.15 + 4.0 * 0.1 * 0.01)


def test_a_far_goal_moves_the_wrist_at_most_speed():
    t = _tracker()
    t.advance(np.zeros(3), np.array([0.0, 1.0, 0.0]))
    np.testing.assert_allclose(t.wrist()[:3], [0.1, 0.015, 0.0])  # 0.15 m/s for 0.1 s
    np.testing.assert_allclose(t.wrist(np.array([0.0, 0.0, 0.5])), [0, 0, 0, 0, 0, 0])
