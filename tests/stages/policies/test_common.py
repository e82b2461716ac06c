"""Tests of the shared helpers: SE(2) pose features, strict configs, batch checks."""

import math

import pytest
import torch

from stages.policies.common import (
    BatchError,
    PolicyConfigError,
    check_batch,
    config_from_dict,
    config_to_dict,
    se2_pose_features,
    shift_history,
    wrap_angle,
)
from stages.policies.tafonet import TaFoNetConfig


def poses(seed: int = 0):
    gen = torch.Generator().manual_seed(seed)
    pose = torch.randn(4, 6, 3, generator=gen)
    goal = torch.randn(4, 3, generator=gen)
    return pose, goal


def test_pose_features_are_invariant_to_a_planar_rigid_motion():
    pose, goal = poses()
    a, (tx, ty) = 0.7, (1.5, -2.0)
    c, s = math.cos(a), math.sin(a)

    def move(p):
        x, y = p[..., 0], p[..., 1]
        return torch.stack([c * x - s * y + tx, s * x + c * y + ty, p[..., 2] + a], -1)

    f0 = se2_pose_features(pose, goal)
    f1 = se2_pose_features(move(pose), move(goal))
    torch.testing.assert_close(f1[..., [0, 1, 3, 4, 5, 6]], f0[..., [0, 1, 3, 4, 5, 6]])
    torch.testing.assert_close(
        wrap_angle(f1[..., 2] - f0[..., 2]), torch.zeros(4, 6), atol=1e-5, rtol=0
    )


def test_pose_features_are_causal_and_start_at_rest():
    pose, goal = poses()
    f0 = se2_pose_features(pose, goal)
    later = pose.clone()
    later[:, 3:] += 1.0
    f1 = se2_pose_features(later, goal)
    assert torch.equal(f1[:, :3], f0[:, :3])
    assert torch.equal(f0[:, 0, :3], torch.zeros(4, 3))
    assert f0.shape == (4, 6, 7)


def test_wrap_angle_range():
    a = torch.linspace(-10, 10, 101)
    w = wrap_angle(a)
    assert (w >= -math.pi).all() and (w < math.pi).all()
    torch.testing.assert_close(torch.sin(w), torch.sin(a), atol=1e-5, rtol=0)


def test_config_dict_round_trip_and_unknown_keys():
    cfg = TaFoNetConfig(d_model=32, cross_finger=False)
    assert config_from_dict(TaFoNetConfig, config_to_dict(cfg)) == cfg
    with pytest.raises(PolicyConfigError, match="d_modle.*valid keys"):
        config_from_dict(TaFoNetConfig, {"d_modle": 3})


def test_check_batch_messages():
    spec = {"a": (2,), "b": (3, 1)}
    ok = {"a": torch.zeros(5, 2), "b": torch.zeros(5, 3, 1)}
    assert check_batch(ok, spec, "m") == 5
    with pytest.raises(BatchError, match=r"lacks key\(s\) \['b'\]"):
        check_batch({"a": ok["a"]}, spec, "m")
    with pytest.raises(
        BatchError, match=r"batch\['b'\] has shape \(4, 3, 1\); expected \(5, 3, 1\)"
    ):
        check_batch({"a": ok["a"], "b": torch.zeros(4, 3, 1)}, spec, "m")
    with pytest.raises(BatchError, match="float tensor"):
        check_batch({"a": torch.zeros(5, 2, dtype=torch.long), "b": ok["b"]}, spec, "m")


def test_shift_history_is_one_offset_per_window_and_feature_plus_a_fifth_per_frame():
    x = torch.zeros(4000, 6, 3)
    out = shift_history(x, 0.1, torch.Generator().manual_seed(0))
    assert out.shape == x.shape
    offset = out.mean(dim=1)  # (B, D): the per-window part (plus the mean of 6 jitters)
    jitter = out - offset[:, None]
    assert abs(float(offset.std()) - math.sqrt(0.1**2 + 0.02**2 / 6)) < 0.005
    assert abs(float(jitter.std()) - 0.02 * math.sqrt(5 / 6)) < 0.001  # about its window mean
    again = shift_history(x, 0.1, torch.Generator().manual_seed(0))
    torch.testing.assert_close(again, out, rtol=0, atol=0)
    torch.testing.assert_close(shift_history(x + 1.0, 0.0), x + 1.0)
