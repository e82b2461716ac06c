"""Tests of DexMove-Policy: shapes, conditioning, invariance, determinism, learning."""

import dataclasses

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from stages.policies import BatchError, DexMoveConfig, DexMovePolicy, PolicyConfigError
from stages.policies.training import TrainConfig, Trainer
from tests.stages.policies.synthetic import dexmove_arrays, tiny_dexmove_config


def fitted(n: int = 8, randomize_head: bool = True, turn: float = 0.0, **kw):
    config = tiny_dexmove_config(**kw)
    arrays = dexmove_arrays(n, config, seed=1, turn=turn)
    model = DexMovePolicy(config)
    model.fit_normalization(arrays)
    if randomize_head:  # the output layer starts at zero; make the condition visible
        with torch.no_grad():
            model.velocity_out.weight.normal_(0.0, 0.3, generator=torch.Generator().manual_seed(0))
    batch = {k: torch.from_numpy(v.astype(np.float32)) for k, v in arrays.items()}
    return model.eval(), batch


def sample(model, batch, seed=0, **kw):
    return model.sample(batch, generator=torch.Generator().manual_seed(seed), **kw)


@pytest.mark.parametrize("n_joints", [16, 22])
def test_sample_shapes_follow_the_joint_count(n_joints):
    model, batch = fitted(n_joints=n_joints)
    action = sample(model, batch)
    assert action.joints.shape == (8, model.config.future, n_joints)
    assert action.wrist.shape == (8, model.config.future, 6)
    assert torch.isfinite(action.joints).all() and torch.isfinite(action.wrist).all()


def test_zero_velocity_at_init_samples_the_offset_prior():
    model, batch = fitted(randomize_head=False, object_frame=False)
    gen = torch.Generator().manual_seed(0)
    x0 = torch.randn((8, model.config.future, model.config.state_dim), generator=gen)
    action = sample(model, batch)
    states = torch.cat([action.joints, action.wrist], -1)
    last = torch.cat([batch["joints"][:, -1], batch["wrist"][:, -1]], -1)
    torch.testing.assert_close(states, model.offset_norm.denormalize(x0) + last[:, None])


def test_sampling_is_deterministic_given_the_generator_and_depends_on_k():
    model, batch = fitted()
    a, b = sample(model, batch, seed=5), sample(model, batch, seed=5)
    assert torch.equal(a.joints, b.joints) and torch.equal(a.wrist, b.wrist)
    assert not torch.equal(a.joints, sample(model, batch, seed=6).joints)
    assert not torch.equal(a.joints, sample(model, batch, seed=5, steps=1).joints)
    assert not torch.equal(a.joints, sample(model, batch, seed=5, method="heun").joints)


@pytest.mark.parametrize("use_forces", [True, False])
def test_desired_forces_condition_the_sample_only_when_enabled(use_forces):
    model, batch = fitted(use_desired_forces=use_forces)
    a = sample(model, batch)
    other = dict(batch, desired_forces=batch["desired_forces"] + 0.002)
    b = sample(model, other)
    changed = not torch.equal(a.joints, b.joints)
    assert changed == use_forces


def test_goal_conditions_the_sample():
    model, batch = fitted()
    b = sample(model, dict(batch, goal=batch["goal"] + torch.tensor([0.05, 0.0, 0.5])))
    assert (b.wrist - sample(model, batch).wrist).abs().max() > 1e-4


def test_sample_is_equivariant_to_planar_translation():
    model, batch = fitted()
    shift = torch.tensor([0.3, -0.2])
    moved = dict(batch)
    moved["object_pose"] = batch["object_pose"].clone()
    moved["object_pose"][..., :2] += shift
    moved["wrist"] = batch["wrist"].clone()
    moved["wrist"][..., :2] += shift
    moved["goal"] = batch["goal"].clone()
    moved["goal"][:, :2] += shift
    a, b = sample(model, batch), sample(model, moved)
    torch.testing.assert_close(b.joints, a.joints, atol=1e-5, rtol=0)
    torch.testing.assert_close(b.wrist[..., :2], a.wrist[..., :2] + shift, atol=1e-5, rtol=0)
    torch.testing.assert_close(b.wrist[..., 2:], a.wrist[..., 2:], atol=1e-5, rtol=0)


def test_flow_matching_loss_decreases_on_learnable_data():
    config = tiny_dexmove_config()
    arrays = dexmove_arrays(256, config, seed=0)
    model = DexMovePolicy(config)
    model.fit_normalization(arrays)
    cfg = TrainConfig(steps=150, batch_size=64, lr=3e-3, schedule="constant")
    losses = Trainer(model, arrays, cfg).run().losses
    assert np.mean(losses[-20:]) < 0.8 * np.mean(losses[:20])


def test_bad_configs_and_batches_raise_clear_errors():
    with pytest.raises(PolicyConfigError, match="sampler"):
        DexMoveConfig(sampler="rk45")
    with pytest.raises(PolicyConfigError, match="n_joints"):
        DexMoveConfig(n_joints=0)
    with pytest.raises(PolicyConfigError, match="wrist_rotation"):
        DexMoveConfig(wrist_rotation="quaternion")
    with pytest.raises(PolicyConfigError, match="euler' without object_frame"):
        DexMoveConfig(wrist_rotation="world", object_frame=False)
    model, batch = fitted()
    with pytest.raises(BatchError, match="joints"):
        model.sample(dict(batch, joints=batch["joints"][..., :-1]))
    with pytest.raises(BatchError, match="future_wrist"):
        model.loss({k: v for k, v in batch.items() if k != "future_wrist"})


def test_wrist_angle_offsets_wrap_across_the_seam():
    model, batch = fitted(object_frame=False)
    b = {k: v.clone() for k, v in batch.items()}
    b["wrist"][:, -1, 5] = torch.pi - 0.01
    b["future_wrist"][:, :, 5] = -torch.pi + 0.01
    last = torch.cat([b["joints"][:, -1], b["wrist"][:, -1]], -1)
    offsets = model._targets(b, last)
    torch.testing.assert_close(offsets[..., -1], torch.full_like(offsets[..., -1], 0.02))


def _turned(batch, angle, origin):
    """The batch with the scene turned by ``angle`` about the vertical through the world origin."""
    rz = Rotation.from_euler("z", angle)
    out = {k: v.clone() for k, v in batch.items()}
    for key in [k for k in ("object_pose", "goal") if k in batch]:
        p = batch[key].double().numpy()
        xy = p[..., :2] @ rz.as_matrix()[:2, :2].T
        out[key] = torch.from_numpy(np.concatenate([xy, p[..., 2:] + angle], -1)).float()
    for key in ("wrist", "future_wrist"):
        w = batch[key].double().numpy()
        xy = (w[..., :2] + origin[:2]) @ rz.as_matrix()[:2, :2].T - origin[:2]
        rot = rz * Rotation.from_euler("XYZ", w[..., 3:].reshape(-1, 3))
        euler = rot.as_euler("XYZ").reshape(w[..., 3:].shape)
        out[key] = torch.from_numpy(np.concatenate([xy, w[..., 2:3], euler], -1)).float()
    return out


def g():
    return torch.Generator().manual_seed(0)


@pytest.mark.parametrize("wrist_rotation", ["euler", "world"])
def test_object_frame_sample_is_equivariant_to_turning_the_scene(wrist_rotation):
    origin = np.array([-0.15, 0.02, 0.3])
    model, batch = fitted(wrist_origin=tuple(origin), wrist_rotation=wrist_rotation, turn=0.05)
    angle = 1.1
    turned = _turned(batch, angle, origin)
    torch.testing.assert_close(model.loss(turned, g()), model.loss(batch, g()), atol=1e-4, rtol=0)
    a, b = sample(model, batch), sample(model, turned)
    torch.testing.assert_close(b.joints, a.joints, atol=1e-4, rtol=0)
    expect = _turned({"wrist": a.wrist, "future_wrist": a.wrist}, angle, origin)["wrist"]
    torch.testing.assert_close(b.wrist[..., :3], expect[..., :3], atol=1e-4, rtol=0)
    r_b = Rotation.from_euler("XYZ", b.wrist[..., 3:].reshape(-1, 3).double().numpy())
    r_e = Rotation.from_euler("XYZ", expect[..., 3:].reshape(-1, 3).double().numpy())
    assert np.max((r_b.inv() * r_e).magnitude()) < 1e-3
    # the world-frame variant is not invariant: the test would catch a frame that does nothing
    world, _ = fitted(object_frame=False)
    assert (world.loss(_turned(batch, angle, origin), g()) - world.loss(batch, g())).abs() > 1e-3


def test_zero_temperature_sampling_ignores_the_noise():
    model, batch = fitted()
    a = sample(model, batch, seed=0, temperature=0.0)
    b = sample(model, batch, seed=1, temperature=0.0)
    torch.testing.assert_close(a.wrist, b.wrist)
    assert (sample(model, batch, seed=1).wrist - a.wrist).abs().max() > 1e-4
    with pytest.raises(PolicyConfigError, match="temperature"):
        sample(model, batch, temperature=-1.0)


def test_without_hand_history_only_the_current_hand_state_conditions():
    model, batch = fitted(hand_history=False)
    changed = {k: v.clone() for k, v in batch.items()}
    changed["wrist"][:, :-1] += 0.05
    changed["joints"][:, :-1] += 0.2
    torch.testing.assert_close(sample(model, changed).wrist, sample(model, batch).wrist)


def _vertical_turn_batch(turn: float):
    """A batch whose hand is tilted (roll 0.4, pitch -0.3 rad) and whose future wrist states
    turn it about the world vertical by ``turn`` [rad] per frame, in place."""
    origin = np.array([-0.15, 0.02, 0.3])
    model, batch = fitted(wrist_origin=tuple(origin), wrist_rotation="world", turn=0.05)
    b = {k: v.clone() for k, v in batch.items()}
    b["wrist"][..., 3:] = torch.tensor([0.4, -0.3, 0.1])
    start = Rotation.from_euler("XYZ", [0.4, -0.3, 0.1])
    for k in range(b["future_wrist"].shape[1]):
        turned = Rotation.from_euler("z", turn * (k + 1)) * start
        b["future_wrist"][:, k, :3] = b["wrist"][:, -1, :3]
        b["future_wrist"][:, k, 3:] = torch.tensor(turned.as_euler("XYZ"), dtype=torch.float32)
    return model, b


def test_world_wrist_rotation_keeps_a_vertical_turn_in_one_coordinate():
    model, b = _vertical_turn_batch(0.2)
    _, _, last = model._features(b)
    world = model._targets(b, last)[..., -3:]
    turns = 0.2 * torch.arange(1, b["future_wrist"].shape[1] + 1, dtype=torch.float32)
    torch.testing.assert_close(world[..., 2], turns.expand_as(world[..., 2]), atol=1e-5, rtol=0)
    assert world[..., :2].abs().max() < 1e-5  # no tilt: the turn is about the vertical
    euler = DexMovePolicy(dataclasses.replace(model.config, wrist_rotation="euler"))
    coupled = euler._targets(b, last)[..., -3:]
    assert coupled[..., :2].abs().max() > 0.03  # the hinge angles all change


def test_world_wrist_rotation_sample_inverts_the_training_targets():
    model, b = _vertical_turn_batch(0.1)
    with torch.no_grad():  # zero velocity: the sample is the prior's draw x0, mapped back
        model.velocity_out.weight.zero_()
        model.velocity_out.bias.zero_()
    x0 = torch.randn((len(b["goal"]), model.config.future, model.config.state_dim), generator=g())
    action = sample(model, b)
    again = dict(b, future_joints=action.joints, future_wrist=action.wrist)
    _, _, last = model._features(again)
    back = model.offset_norm.normalize(model._targets(again, last))
    torch.testing.assert_close(back, x0, atol=2e-3, rtol=0)


def test_history_noise_trains_on_a_shifted_joint_history_with_targets_from_it():
    from stages.policies.common import shift_history

    noisy, batch = fitted(history_noise=0.05)
    clean = DexMovePolicy(dataclasses.replace(noisy.config, history_noise=0.0))
    clean.load_state_dict(noisy.state_dict())

    def gen():
        return torch.Generator().manual_seed(3)

    # exactly the clean loss on the history shifted by the same draw (the targets are then
    # offsets from the shifted last state), and not the clean loss on the recorded history
    g = gen()
    shifted = dict(batch, joints=shift_history(batch["joints"], 0.05, g))
    want = clean.loss(shifted, g)
    got = noisy.loss(batch, gen())
    torch.testing.assert_close(got, want, rtol=0, atol=0)
    assert not torch.allclose(got, clean.loss(batch, gen()))
    torch.testing.assert_close(noisy.loss(batch, gen()), got, rtol=0, atol=0)  # deterministic
    # sampling never adds it
    torch.testing.assert_close(sample(noisy, batch).joints, sample(clean, batch).joints)
    with pytest.raises(PolicyConfigError, match="history_noise"):
        DexMoveConfig(history_noise=-0.01)
