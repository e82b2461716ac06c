"""The trained residual as a ResidualPolicy: bounds, round trip, bad checkpoints."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from stages.compose.ppo import PPOParams, train
from stages.compose.protocol import ResidualPolicy
from stages.compose.residual import (
    CONFIG_FILE,
    MODEL_FILE,
    ResidualCheckpointError,
    TrainedResidual,
    load_residual,
    save_residual,
)
from tests.stages.compose.tiny_env import TargetEnv

PARAMS = PPOParams(num_envs=8, num_steps_per_env=8, iterations=2, checkpoint_every=2)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    run = train(lambda: TargetEnv(8), PARAMS, 0, tmp_path_factory.mktemp("run"))
    out = tmp_path_factory.mktemp("residual")
    save_residual(out, run.actor_state, PARAMS, 3, 2, {"kind": "test"})
    return run, out


def test_round_trip_is_the_actor_mean(trained):
    run, out = trained
    pol = load_residual(out)
    assert isinstance(pol, ResidualPolicy)
    assert (pol.obs_dim, pol.act_dim, pol.meta) == (3, 2, {"kind": "test"})
    obs = np.random.default_rng(0).uniform(-0.5, 0.5, (5, 3)).astype(np.float32)
    direct = TrainedResidual(run.actor_state, pol.network, 3, 2).act(obs)
    np.testing.assert_array_equal(pol.act(obs), direct)
    assert pol.act(obs).shape == (5, 2) and pol.act(obs).dtype == np.float32
    np.testing.assert_array_equal(pol.act(obs), pol.act(obs))  # deterministic


def test_output_stays_in_unit_box(trained):
    run, out = trained
    state = {k: v.clone() for k, v in run.actor_state.items()}
    last = max(k for k in state if k.startswith("mlp.") and k.endswith(".bias"))
    state[last] += 50.0  # a mean far outside [-1, 1]
    pol = TrainedResidual(state, load_residual(out).network, 3, 2)
    obs = np.random.default_rng(1).normal(0, 30, (64, 3)).astype(np.float32)
    u = pol.act(obs)
    assert u.min() >= -1.0 and u.max() <= 1.0
    assert np.isclose(u.max(), 1.0)


def test_wrong_observation_width_is_named(trained):
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        load_residual(trained[1]).act(np.zeros((2, 4), np.float32))


def _copy(src, dst):
    dst.mkdir()
    for name in (CONFIG_FILE, MODEL_FILE):
        (dst / name).write_bytes((src / name).read_bytes())
    return dst


@pytest.mark.parametrize(
    "damage, words",
    [
        (lambda d: (d / MODEL_FILE).write_bytes(b"\x00garbage"), "unreadable"),
        (lambda d: (d / MODEL_FILE).unlink(), "missing residual.pt"),
        (lambda d: (d / CONFIG_FILE).write_text("{"), "not a residual config"),
        (
            lambda d: (d / CONFIG_FILE).write_text(
                json.dumps({**json.loads((d / CONFIG_FILE).read_text()), "obs_dim": 7})
            ),
            "do not fit",
        ),
        (
            lambda d: torch.save({"mlp.0.weight": torch.zeros(2, 2)}, d / MODEL_FILE),
            "do not fit",
        ),
    ],
)
def test_bad_checkpoint_is_one_line(trained, tmp_path, damage, words):
    d = _copy(trained[1], tmp_path / "r")
    damage(d)
    with pytest.raises(ResidualCheckpointError) as e:
        load_residual(d)
    assert words in str(e.value) and "\n" not in str(e.value)


def test_saved_bytes_are_reproducible(trained, tmp_path):
    run, out = trained
    save_residual(tmp_path, run.actor_state, PARAMS, 3, 2, {"kind": "test"})
    for name in (CONFIG_FILE, MODEL_FILE):
        assert (tmp_path / name).read_bytes() == (out / name).read_bytes()
