"""Tests of TaFo-Net: causality, cross-finger and shear ablations, shapes, learning."""

import numpy as np
import pytest
import torch

from stages.policies import BatchError, NormalizerNotFittedError, PolicyConfigError, TaFoNet
from stages.policies.tafonet import TaFoNetConfig
from stages.policies.training import TrainConfig, Trainer
from tests.stages.policies.synthetic import marker_layout, tafonet_arrays, tiny_tafonet_config


def fitted(**kw) -> tuple[TaFoNet, dict[str, torch.Tensor]]:
    config = tiny_tafonet_config(**kw)
    arrays = tafonet_arrays(8, config.history, config.future, seed=1)
    model = TaFoNet(config, marker_layout())
    model.fit_normalization(arrays)
    batch = {k: torch.from_numpy(v) for k, v in arrays.items()}
    return model.eval(), batch


def history(batch, h):
    return batch["tactile"][:, :h].clone(), batch["object_pose"].clone(), batch["goal"]


def test_shapes_of_forward_and_predict():
    model, batch = fitted()
    c = model.config
    tac, pose, goal = history(batch, c.history)
    out = model(tac, pose, goal)
    assert out.forces.shape == (8, c.history, c.future, 5)
    assert out.tactile.shape == (8, c.history, c.future, 5, 33, 4)
    pred = model.predict(tac[:, -2:], pose[:, -2:], goal)  # shorter history is allowed
    assert pred.forces.shape == (8, c.future, 5)
    assert pred.tactile.shape == (8, c.future, 5, 33, 4)
    assert (pred.forces >= 0).all() and (pred.tactile[..., 0] >= 0).all()
    assert ((pred.tactile[..., 3] >= 0) & (pred.tactile[..., 3] <= 1)).all()


@pytest.mark.parametrize("grad", [True, False])  # no_grad takes torch's fused fast path
def test_temporal_attention_is_causal(grad):
    model, batch = fitted()
    tac, pose, goal = history(batch, model.config.history)
    i = 1
    with torch.set_grad_enabled(grad):
        before = model.encode(tac, pose, goal)
        tac[:, i + 1 :] += torch.randn_like(tac[:, i + 1 :])
        pose[:, i + 1 :] += 0.3
        after = model.encode(tac, pose, goal)
    torch.testing.assert_close(after[:, : i + 1], before[:, : i + 1], rtol=0, atol=1e-5)
    assert (after[:, i + 1 :] - before[:, i + 1 :]).abs().max() > 1e-2


@pytest.mark.parametrize("cross_finger", [True, False])
def test_cross_finger_flag_controls_dependence_between_fingers(cross_finger):
    model, batch = fitted(cross_finger=cross_finger)
    tac, pose, goal = history(batch, model.config.history)
    before = model.encode(tac, pose, goal)
    tac[:, :, 2] += torch.randn_like(tac[:, :, 2])  # only finger 2 changes
    after = model.encode(tac, pose, goal)
    others = [0, 1, 3, 4]
    change = (after[:, :, others] - before[:, :, others]).abs().max().item()
    assert (after[:, :, 2] - before[:, :, 2]).abs().max() > 1e-2
    if cross_finger:
        assert change > 1e-3
    else:
        assert change < 1e-5


def test_cross_finger_ablation_drops_its_layers():
    on, _ = fitted(cross_finger=True)
    off, _ = fitted(cross_finger=False)
    assert off.n_parameters() < on.n_parameters()


@pytest.mark.parametrize("use_shear", [True, False])
def test_shear_flag_controls_whether_shear_is_seen(use_shear):
    model, batch = fitted(use_shear=use_shear)
    tac, pose, goal = history(batch, model.config.history)
    before = model(tac, pose, goal)
    tac[..., 1:3] += 1e-3 * torch.randn_like(tac[..., 1:3])
    after = model(tac, pose, goal)
    change = (after.forces - before.forces).abs().max().item()
    assert change > 1e-4 if use_shear else change == 0.0
    pred = model.predict(tac, pose, goal)
    assert (pred.tactile[..., 1:3] == 0).all() != use_shear


def test_loss_decreases_on_learnable_data():
    config = tiny_tafonet_config()
    arrays = tafonet_arrays(128, config.history, config.future, seed=0)
    model = TaFoNet(config, marker_layout())
    model.fit_normalization(arrays)
    cfg = TrainConfig(steps=60, batch_size=16, lr=3e-3, schedule="constant")
    losses = Trainer(model, arrays, cfg).run().losses
    assert np.mean(losses[-10:]) < 0.7 * np.mean(losses[:10])


def test_initialization_depends_only_on_init_seed():
    a = TaFoNet(tiny_tafonet_config(init_seed=3), marker_layout())
    torch.manual_seed(123)  # the global RNG must not matter
    b = TaFoNet(tiny_tafonet_config(init_seed=3), marker_layout())
    c = TaFoNet(tiny_tafonet_config(init_seed=4), marker_layout())
    sa, sb, sc = a.state_dict(), b.state_dict(), c.state_dict()
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    assert not all(torch.equal(sa[k], sc[k]) for k in sa)


def test_bad_inputs_and_configs_raise_clear_errors():
    with pytest.raises(PolicyConfigError, match="n_heads"):
        TaFoNetConfig(d_model=30, n_heads=4)
    with pytest.raises(PolicyConfigError, match="fusion_layers"):
        TaFoNetConfig(fusion_layers=0)
    with pytest.raises(BatchError, match="marker_positions"):
        TaFoNet(tiny_tafonet_config(), np.zeros((32, 2)))
    model, batch = fitted()
    tac, pose, goal = history(batch, model.config.history)
    with pytest.raises(BatchError, match="history"):
        model(torch.cat([tac, tac], 1), torch.cat([pose, pose], 1), goal)
    with pytest.raises(BatchError, match="object_pose"):
        model(tac, pose[:, :-1], goal)
    with pytest.raises(BatchError, match="lacks"):
        model.loss({"tactile": batch["tactile"]})
    fresh = TaFoNet(tiny_tafonet_config(), marker_layout())
    with pytest.raises(NormalizerNotFittedError, match="fit_normalization"):
        fresh(tac, pose, goal)
