"""The DexMove-Policy rotation augmentation turns the scene rigidly about the vertical."""

import numpy as np
from scipy.spatial.transform import Rotation

from stages.train.data import rotate_windows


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
