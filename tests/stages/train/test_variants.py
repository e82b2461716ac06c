"""DexMove-Policy's ablation models: each lacks exactly the input its name says."""

import pytest
import torch

from stages.policies import dexmove_features
from stages.train.config import DEXMOVE_VARIANTS, FORECAST_VARIANTS, MODELS, TrainStageConfig
from stages.train.stage import build_model, train_config


def _batch(c, forces: float):
    g = torch.Generator().manual_seed(0)
    h, tf, f = c.history, c.future, c.n_fingers
    return {
        "joints": torch.randn(2, h, c.n_joints, generator=g),
        "wrist": torch.randn(2, h, 6, generator=g) * 0.01,
        "object_pose": torch.randn(2, h, 3, generator=g) * 0.01,
        "contacts": torch.full((2, h, f), 1.0 if forces else 0.0),
        "forces": torch.full((2, h, f), forces),
        "goal": torch.randn(2, 3, generator=g) * 0.05,
        "desired_forces": torch.full((2, tf, f), forces),
    }


@pytest.mark.parametrize("name", list(DEXMOVE_VARIANTS))
def test_each_dexmove_model_conditions_on_the_inputs_its_name_says(name):
    cfg = TrainStageConfig()
    net = build_model(name, cfg, "dexforge_right")
    c = net.config
    # the experiments keep them
    desired = name in ("dexmove", "dexmove_desired_only", *FORECAST_VARIANTS)
    measured = name in ("dexmove", "dexmove_no_force", "dexmove_forecast")
    assert c.use_desired_forces == desired
    assert c.tactile_history == measured
    # measured contacts and forces reach the history features unless the model is tactile-free
    quiet, loud = _batch(c, 0.0), _batch(c, 3.0)
    same = torch.equal(
        dexmove_features.condition_features(c, quiet)[0],
        dexmove_features.condition_features(c, loud)[0],
    )
    assert same == (not measured)
    # desired forces reach the encoded condition only for the models that keep them
    net.eval()
    dims = (("history_norm", c.history_feature_dim), ("goal_norm", 4), ("force_norm", c.n_fingers))
    for k, v in dims:
        getattr(net, k).fit(torch.randn(64, v))
    with torch.no_grad():
        a = dict(quiet)
        b = {**quiet, "desired_forces": torch.full_like(quiet["desired_forces"], 5.0)}
        if c.tactile_history is False:
            b["forces"] = torch.full_like(b["forces"], 5.0)
        differ = not torch.allclose(net.encode(a)[0], net.encode(b)[0])
    assert differ == desired
    assert train_config(name, cfg).steps == cfg.dexmove.steps  # one training section


def test_the_default_models_leave_the_ablations_to_the_study_profile():
    cfg = TrainStageConfig()
    assert cfg.models == MODELS[:5] and cfg.num_shards == 5
    assert set(DEXMOVE_VARIANTS) <= set(MODELS)
