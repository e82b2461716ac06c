"""The object-centric frame of DexMove-Policy (stages/policies/frames.py)."""

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from stages.policies import frames


def test_euler_matrix_round_trip_matches_scipy_intrinsic_xyz():
    e = torch.tensor(np.random.default_rng(0).uniform(-1.2, 1.2, (20, 3)))
    want = Rotation.from_euler("XYZ", e.numpy()).as_matrix()
    np.testing.assert_allclose(frames.euler_to_matrix(e).numpy(), want, atol=1e-12)
    torch.testing.assert_close(frames.matrix_to_euler(frames.euler_to_matrix(e)), e)


def test_planar_in_frame_puts_the_reference_at_the_origin_facing_x():
    ref = torch.tensor([0.3, -0.1, np.pi / 2])
    pose = torch.tensor([0.3, 0.1, np.pi / 2 + 0.2])  # 0.2 m along the reference's heading
    torch.testing.assert_close(
        frames.planar_in_frame(pose, ref), torch.tensor([0.2, 0.0, 0.2]), atol=1e-6, rtol=0
    )


def test_wrist_round_trip_and_unwrap_toward_near():
    rng = np.random.default_rng(1)
    wrist = torch.tensor(rng.uniform(-1.0, 1.0, (7, 6)))
    ref = torch.tensor(rng.uniform(-1.0, 1.0, (7, 3)))
    origin = torch.tensor([-0.15, 0.0, 0.5], dtype=torch.float64)
    pos, rot = frames.wrist_in_frame(wrist, ref, origin)
    back = frames.wrist_from_frame(pos, frames.matrix_to_euler(rot), ref, origin, wrist[:, 3:])
    torch.testing.assert_close(back, wrist)
    # the frame's position is the wrist's world position relative to the object, turned
    world = wrist[:, :2] + origin[:2] - ref[:, :2]
    torch.testing.assert_close(pos[:, :2].norm(dim=-1), world.norm(dim=-1))
    near = wrist[:, 3:] + 2 * torch.pi
    far = frames.wrist_from_frame(pos, frames.matrix_to_euler(rot), ref, origin, near)
    torch.testing.assert_close(far[:, 3:], wrist[:, 3:] + 2 * torch.pi)


def test_rotation_log_and_exp_are_scipy_rotation_vectors_and_inverse():
    rng = np.random.default_rng(2)
    axis = rng.normal(size=(50, 3))
    vec = axis / np.linalg.norm(axis, axis=1, keepdims=True) * rng.uniform(0, 3.0, (50, 1))
    vec[0] = 0.0  # the identity
    vec[1] = [1e-9, -2e-9, 0.0]  # below the small-angle switch
    r = torch.tensor(vec)
    np.testing.assert_allclose(
        frames.rotation_exp(r).numpy(), Rotation.from_rotvec(vec).as_matrix(), atol=1e-12
    )
    mats = torch.tensor(Rotation.from_rotvec(vec).as_matrix())
    np.testing.assert_allclose(frames.rotation_log(mats).numpy(), vec, atol=1e-10)
    # float32, as in training: a 1 mrad tilt is resolved, not lost to rounding
    small = torch.tensor([[1e-3, 0.0, 0.2]], dtype=torch.float32)
    torch.testing.assert_close(
        frames.rotation_log(frames.rotation_exp(small)), small, atol=2e-6, rtol=0
    )


def test_rotation_log_is_exact_near_half_a_turn():
    rng = np.random.default_rng(3)
    axis = rng.normal(size=(20, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    angle = np.concatenate([np.full(10, np.pi), np.pi - rng.uniform(1e-7, 2e-3, 10)])
    mats = Rotation.from_rotvec(axis * angle[:, None]).as_matrix()
    vec = frames.rotation_log(torch.tensor(mats))
    np.testing.assert_allclose(vec.norm(dim=-1).numpy(), angle, atol=1e-7)
    np.testing.assert_allclose(frames.rotation_exp(vec).numpy(), mats, atol=1e-7)
    # short of pi the sign of the axis is the rotation's own
    np.testing.assert_allclose(vec[10:].numpy(), axis[10:] * angle[10:, None], atol=1e-6)
