"""The forecast variants (dexmove_forecast*): trained on TaFo-Net's own forecasts as desired
forces, with desired-force dropout (stages/train/forecasts.py)."""

import numpy as np
import pytest
import torch

from pipeline.config import ConfigError, build_config
from stages.policies import TaFoNet, Trainer
from stages.policies.train_config import TrainConfig
from stages.relocation.planners import _stack
from stages.train.config import FORECAST_VARIANTS, TrainStageConfig
from stages.train.data import SequenceArrays, window_indices
from stages.train.forecasts import desired_force_dropout, forecast_desired_forces
from stages.train.stage import build_model

TINY = {
    "history": 3,
    "future": 2,
    "tafonet": {"d_model": 8, "n_heads": 2, "spatial_dim": 8},
    "dexmove": {"d_model": 8, "n_heads": 2, "encoder_layers": 1, "decoder_layers": 1},
}


def _cfg(**over):
    raw = {**TINY, **over}
    return build_config(TrainStageConfig, raw, "train")


def _episodes(net: TaFoNet, lengths, seed=0):
    """Random frames of episodes of ``lengths`` (the features TaFo-Net reads; one goal per
    episode, as recorded)."""
    rng = np.random.default_rng(seed)
    c, n = net.config, int(sum(lengths))
    tactile = rng.random((n, c.n_fingers, c.n_markers, 4)).astype(np.float32) * 1e-3
    tactile[..., 3] = tactile[..., 3] > 5e-4
    goals = rng.normal(0, 0.1, (len(lengths), 3)).astype(np.float32)
    return {
        "observation.tactile": tactile,
        "observation.object_pose_planar": rng.normal(0, 0.05, (n, 3)).astype(np.float32),
        "observation.goal_pose": np.repeat(goals, lengths, axis=0),
    }


def _fitted_tafonet(cfg):
    net = build_model("tafonet", cfg, "dexforge_right")
    c = net.config
    frames = _episodes(net, [40], seed=1)
    rng = np.random.default_rng(2)
    windows, _ = window_indices([40], c.history, c.future)
    net.fit_normalization(
        {
            "tactile": frames["observation.tactile"][windows],
            "forces": np.abs(rng.normal(0, 1e-3, (*windows.shape, c.n_fingers))),
            "object_pose": frames["observation.object_pose_planar"][windows[:, : c.history]],
            "goal": frames["observation.goal_pose"][windows[:, 0]],
        }
    )
    with torch.no_grad():  # an untrained head forecasts ~the mean: make it depend on the input
        net.force_head.weight.normal_(0, 1.0, generator=torch.Generator().manual_seed(3))
    return net.eval()


def test_training_forecasts_are_what_the_planner_gets_on_the_same_history():
    """Each window's desired forces = TaFo-Net's forecast from the history the planner stacks
    at that frame (its first frames padded with the episode's first one)."""
    cfg = _cfg()
    net = _fitted_tafonet(cfg)
    h, tf = cfg.history, cfg.future
    lengths = [5, 7]
    frames = _episodes(net, lengths)
    windows, episode = window_indices(lengths, h, tf)
    seq = SequenceArrays(frames, windows, episode)
    got = forecast_desired_forces(net, seq, h, batch=3)  # batches straddle the episodes
    assert got.shape == (len(windows), tf, net.config.n_fingers) and got.dtype == np.float32
    starts = np.cumsum(lengths) - lengths
    row = 0
    for start, n in zip(starts, lengths, strict=True):
        recorded = [{k: v[start + t] for k, v in frames.items()} for t in range(n)]
        for t in range(n - 1):  # window positions 0 .. T-2
            hist = recorded[: t + 1]
            pred = net.predict(
                torch.from_numpy(_stack(hist, "observation.tactile", h))[None],
                torch.from_numpy(_stack(hist, "observation.object_pose_planar", h))[None],
                torch.as_tensor(hist[0]["observation.goal_pose"])[None],
            )
            np.testing.assert_allclose(got[row], pred.forces[0].numpy(), rtol=1e-5, atol=1e-9)
            row += 1
    assert row == len(windows)
    assert np.ptp(got) > 0  # the forecasts depend on the window (the check is not vacuous)


def test_a_longer_history_than_tafonets_is_refused():
    cfg = _cfg()
    net = _fitted_tafonet(cfg)
    frames = _episodes(net, [6])
    windows, episode = window_indices([6], cfg.history + 1, cfg.future)
    with pytest.raises(ValueError, match="exceeds TaFo-Net's history"):
        forecast_desired_forces(net, SequenceArrays(frames, windows, episode), cfg.history + 1)


def _batch(n=20_000, tf=2, f=5):
    g = torch.Generator().manual_seed(0)
    return {
        "desired_forces": torch.rand(n, tf, f, generator=g) + 0.1,  # > 0 everywhere
        "forces": torch.rand(n, 3, f, generator=g),
    }


def test_dropout_zeroes_whole_samples_at_the_configured_rate_with_a_fixed_seed():
    batch = _batch()
    drop = desired_force_dropout(0.2)
    masks = []
    for seed in (0, 0, 1):
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            out = drop(batch)
        d = out["desired_forces"]
        zero = (d == 0).all(dim=(1, 2))
        kept = (d == batch["desired_forces"]).all(dim=(1, 2))
        assert bool((zero | kept).all())  # a sample's forces are dropped all together or kept
        assert 0.19 < zero.float().mean().item() < 0.21  # 20 % of 20 000: sd 0.3 %
        assert out["forces"] is batch["forces"]  # the measured forces are never touched
        masks.append(zero)
    assert torch.equal(masks[0], masks[1]) and not torch.equal(masks[0], masks[2])
    assert (batch["desired_forces"] > 0).all()  # the input batch is not modified


def test_no_dropout_is_no_transform_and_bad_rates_are_refused():
    assert desired_force_dropout(0.0) is None
    for p in (-0.1, 1.0):
        with pytest.raises(ValueError, match=r"in \[0, 1\)"):
            desired_force_dropout(p)
    with pytest.raises(ConfigError, match="forecast_dropout"):
        _cfg(dexmove={**TINY["dexmove"], "forecast_dropout": 0.99})


def test_a_forecast_variant_with_a_dagger_round_is_a_one_line_error():
    dagger = {**TINY["dexmove"], "dagger_per_object": 4}
    with pytest.raises(ConfigError, match="dagger_per_object=4 adds windows") as err:
        _cfg(models=["dexmove_forecast"], num_shards=1, dexmove=dagger)
    assert "\n" not in str(err.value)
    _cfg(models=["dexmove"], num_shards=1, dexmove=dagger)  # the recorded-force variants may


def _dexmove_trainer(transform, steps=6, root=None):
    cfg = _cfg()
    net = build_model("dexmove_forecast", cfg, "dexforge_right")
    rng = np.random.default_rng(0)
    arrays = {
        k: rng.normal(0, 0.05, (64, *shape)).astype(np.float32)
        for k, shape in net.batch_spec().items()
    }
    arrays["contacts"] = (arrays["contacts"] > 0).astype(np.float32)
    arrays["desired_forces"] = np.abs(arrays["desired_forces"])
    net.fit_normalization(arrays)
    every = 2 if root else 0
    tc = TrainConfig(steps=steps, batch_size=8, seed=0, checkpoint_every=every, log_every=0)
    return net, Trainer(net, arrays, tc, root, transform=transform)


def _state(net):
    return {k: v.clone() for k, v in net.state_dict().items()}


def test_the_trainer_feeds_the_dropped_batch_to_the_loss_reproducibly_and_resumably(tmp_path):
    seen = []
    drop = desired_force_dropout(0.5)

    def spy(batch):
        out = drop(batch)
        seen.append(out["desired_forces"].clone())
        return out

    net, trainer = _dexmove_trainer(spy)
    trainer.run()
    assert len(seen) == 6 and any((s == 0).all(dim=(1, 2)).any() for s in seen)
    a = _state(net)
    net, trainer = _dexmove_trainer(drop)
    trainer.run()
    assert all(torch.equal(a[k], v) for k, v in _state(net).items())  # seeded: the same run
    net, trainer = _dexmove_trainer(None)
    trainer.run()
    assert not all(torch.equal(a[k], v) for k, v in _state(net).items())  # dropout did act
    # interrupted after step 4 and resumed: the dropout stream continues where it was
    root = tmp_path / "ckpt"
    _, trainer = _dexmove_trainer(drop, root=root)
    trainer.run(until=4)
    net, trainer = _dexmove_trainer(drop, root=root)
    assert trainer.resume() and trainer.step == 4
    trainer.run()
    assert all(torch.equal(a[k], v) for k, v in _state(net).items())


def test_the_forecast_variants_read_the_default_tafonet():
    assert set(FORECAST_VARIANTS.values()) == {"tafonet"}
    cfg = TrainStageConfig()
    assert not set(FORECAST_VARIANTS) & set(cfg.models)  # in no default model list
    assert cfg.dexmove.forecast_dropout == 0.2


@pytest.mark.slow
def test_the_variant_trains_on_the_forecasts_of_the_tafonet_models_own_weights(upstream, tmp_path):
    from stages.policies import load_model
    from stages.train.stage import forecaster, model_arrays, train_model
    from tests.stages.train.test_stage import _views

    cfg, views = _views(upstream)
    train_model("tafonet", cfg, views, tmp_path / "t", None)
    own = load_model(tmp_path / "t" / "models" / "tafonet").state_dict()
    tafo = forecaster("dexmove_forecast", cfg, views, tmp_path / "cache")
    assert not tafo.training
    assert all(torch.equal(own[k], v) for k, v in tafo.state_dict().items())  # the same net
    recorded = model_arrays("dexmove", cfg, views)
    arrays = model_arrays("dexmove_forecast", cfg, views, tafonet=tafo)
    assert set(arrays) == set(recorded)
    for k in recorded:  # the windows and every other input are the default variant's
        if k != "desired_forces":
            assert np.array_equal(arrays[k], recorded[k]), k
    forecast = arrays["desired_forces"]
    assert forecast.shape == recorded["desired_forces"].shape and (forecast >= 0).all()
    assert not np.allclose(forecast, recorded["desired_forces"])
    with pytest.raises(ValueError, match="needs a trained TaFo-Net"):
        model_arrays("dexmove_forecast", cfg, views)
    with pytest.raises(ValueError, match="takes no"):
        model_arrays("dexmove", cfg, views, tafonet=tafo)
    # trained: its desired-force statistics are the forecasts' (not the recorded forces')
    train_model("dexmove_forecast", cfg, views, tmp_path / "f", tmp_path / "cache")
    net = load_model(tmp_path / "f" / "models" / "dexmove_forecast")
    mean = torch.as_tensor(forecast.reshape(-1, forecast.shape[-1]).mean(0))
    assert torch.allclose(net.force_norm.mean.reshape(-1), mean, rtol=1e-4, atol=1e-9)
    other = torch.as_tensor(recorded["desired_forces"].reshape(-1, forecast.shape[-1]).mean(0))
    assert not torch.allclose(net.force_norm.mean.reshape(-1), other, rtol=1e-2)
    assert net.config.use_desired_forces and net.config.tactile_history


@pytest.mark.slow
def test_the_dropout_rate_does_not_reach_the_recorded_force_variants(upstream, tmp_path):
    from dataclasses import replace

    from stages.policies import load_model
    from stages.train.stage import train_model
    from tests.stages.train.test_stage import _views

    cfg, views = _views(upstream)
    weights = {}
    for p in (0.0, 0.5):
        c = replace(cfg, dexmove=replace(cfg.dexmove, forecast_dropout=p))
        for name in ("dexmove", "dexmove_forecast"):
            train_model(name, c, views, tmp_path / f"{p}", None)
            weights[p, name] = load_model(tmp_path / f"{p}" / "models" / name).state_dict()
    same = {n: all(torch.equal(weights[0.0, n][k], weights[0.5, n][k]) for k in weights[0.0, n])
            for n in ("dexmove", "dexmove_forecast")}  # fmt: skip
    assert same == {"dexmove": True, "dexmove_forecast": False}
