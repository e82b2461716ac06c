"""Planar frames and scene turns of training samples (stages/train/geometry.py)."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from stages.relocation.geometry import (
    goal_in_start_frame,
    goal_offset,
    rotate_sample,
    rotate_windows,
)


def _windows(rng, n=6, h=3, tf=2):
    def wrist(t):
        w = rng.normal(size=(n, t, 6)) * 0.1
        w[..., 3:] = rng.uniform(-1.0, 1.0, size=(n, t, 3))
        return w.astype(np.float32)

    return {
        "wrist": wrist(h),
        "future_wrist": wrist(tf),
        "object_pose": (rng.normal(size=(n, h, 3)) * 0.1).astype(np.float32),
        "goal": (rng.normal(size=(n, 3)) * 0.1).astype(np.float32),
        "joints": rng.normal(size=(n, h, 4)).astype(np.float32),
    }


def test_rotation_preserves_relative_geometry_and_inverts():
    rng = np.random.default_rng(0)
    arr, hand_pos, angle = _windows(rng), np.array([0.1, -0.2, 0.6]), 1.1
    out = rotate_windows(arr, angle, hand_pos)
    np.testing.assert_array_equal(out["joints"], arr["joints"])  # hand-frame: unchanged
    for key in ("wrist", "future_wrist"):
        before = hand_pos[:2] + arr[key][..., :2] - arr["object_pose"][:, -1:, :2]
        after = hand_pos[:2] + out[key][..., :2] - out["object_pose"][:, -1:, :2]
        c, s = np.cos(angle), np.sin(angle)
        turned = np.stack(
            [c * before[..., 0] - s * before[..., 1], s * before[..., 0] + c * before[..., 1]], -1
        )
        np.testing.assert_allclose(after, turned, atol=1e-5)
        r0 = Rotation.from_euler("XYZ", arr[key][0, 0, 3:].astype(np.float64))
        r1 = Rotation.from_euler("XYZ", out[key][0, 0, 3:].astype(np.float64))
        np.testing.assert_allclose(
            r1.as_matrix(), (Rotation.from_euler("z", angle) * r0).as_matrix(), atol=1e-5
        )
    dyaw = np.angle(np.exp(1j * (out["goal"][:, 2] - arr["goal"][:, 2] - angle)))
    np.testing.assert_allclose(dyaw, 0.0, atol=1e-5)
    back = rotate_windows(out, -angle, hand_pos)
    for key in ("wrist", "future_wrist", "object_pose", "goal"):
        err = np.angle(np.exp(1j * (back[key] - arr[key]).astype(np.float64)))
        np.testing.assert_allclose(err, 0.0, atol=1e-5)


def test_goal_in_start_frame_rotates_into_the_start_pose():
    start = np.array([1.0, 2.0, np.pi / 2])
    goal = np.array([1.0, 3.0, np.pi / 2 + 0.3])
    rel = goal_in_start_frame(start, goal)[0]
    np.testing.assert_allclose(rel, [1.0, 0.0, 0.3], atol=1e-12)


def test_rotate_sample_turns_cloud_goal_and_wrist_rigidly():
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
