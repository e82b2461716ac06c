"""rsl-rl PPO through the ResidualEnv adapter: learning, resume, curves, settings."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from stages.compose.ppo import PPOConfigError, PPOParams, RslVecEnv, finish, train
from stages.compose.ppo_log import CURVES_FILE, TB_FILE, CheckpointError, read_curves
from stages.compose.residual import TrainedResidual
from tests.stages.compose.tiny_env import Interrupted, KilledEnv, TargetEnv

PARAMS = PPOParams(num_envs=16, num_steps_per_env=16, iterations=12, checkpoint_every=4)


def _same(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


@pytest.fixture(scope="module")
def baseline(tmp_path_factory):
    """An uninterrupted run (the reference of the resume tests)."""
    return train(lambda: TargetEnv(16), PARAMS, 3, tmp_path_factory.mktemp("base"))


def test_short_run_improves_its_return(baseline):
    rows = baseline.rows
    assert [r["iteration"] for r in rows] == list(range(PARAMS.iterations))
    assert rows[-1]["env_steps"] == PARAMS.total_steps
    first, last = rows[0]["mean_return"], rows[-1]["mean_return"]
    # a random start (std 0.5 around 0) scores about -4.8 over 8 steps; 12 iterations: ~-2.8
    assert first < -4.0
    assert last > first + 1.5, (first, last)
    assert rows[-1]["action_std"] < rows[0]["action_std"]
    # the deterministic policy (the actor's mean) hits the targets: its error is a fraction of
    # the error of doing nothing (u = 0: E|t|^2 = 0.24)
    net = {"hidden_dims": [64, 64], "activation": "elu", "obs_normalization": True}
    pol = TrainedResidual(baseline.actor_state, {**net, "init_std": 0.5}, 3, 2)
    rng = np.random.default_rng(9)
    t = rng.uniform(-0.6, 0.6, (256, 2))
    obs = np.c_[t, rng.integers(0, 8, 256) / 8].astype(np.float32)
    err = ((pol.act(obs) - t) ** 2).sum(axis=1).mean()
    assert err < 0.25 * (t**2).sum(axis=1).mean(), err


def test_same_seed_same_weights_other_seed_not(baseline, tmp_path):
    again = train(lambda: TargetEnv(16), PARAMS, 3, tmp_path / "a")
    assert _same(again.actor_state, baseline.actor_state)
    assert again.rows == baseline.rows
    other = train(lambda: TargetEnv(16), PARAMS, 4, tmp_path / "b", until=1)
    assert not torch.equal(other.actor_state["mlp.0.weight"], baseline.actor_state["mlp.0.weight"])


def test_kill_mid_iteration_resumes_bit_identical(baseline, tmp_path):
    run = tmp_path / "run"
    # dies in iteration 6 (of 16 x 16 steps each): the checkpoint after iteration 4 survives
    with pytest.raises(Interrupted):
        train(lambda: KilledEnv(kill_at=16 * 5 + 3, num_envs=16), PARAMS, 3, run)
    assert (run / "checkpoint.pt").is_file()
    resumed = train(lambda: KilledEnv(kill_at=10**9, num_envs=16), PARAMS, 3, run)
    assert resumed.resumed_from == 4
    assert _same(resumed.actor_state, baseline.actor_state)
    assert resumed.rows == baseline.rows


def test_pause_and_resume_with_a_pickled_env(baseline, tmp_path):
    run = tmp_path / "run"
    paused = train(lambda: TargetEnv(16), PARAMS, 3, run, until=8)
    assert paused.iterations == 8
    resumed = train(lambda: TargetEnv(16), PARAMS, 3, run)
    assert (resumed.resumed_from, resumed.iterations) == (8, 12)
    assert _same(resumed.actor_state, baseline.actor_state)
    assert resumed.rows == baseline.rows


def test_corrupt_resume_checkpoint_is_one_line(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "checkpoint.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError) as e:
        train(lambda: TargetEnv(16), PARAMS, 3, run)
    msg = str(e.value)
    assert "\n" not in msg and "checkpoint.pt" in msg and "delete it" in msg


def test_curves_csv_and_tensorboard_agree(baseline, tmp_path):
    finish(baseline, tmp_path)
    rows = read_curves(tmp_path / CURVES_FILE)
    assert [r["env_steps"] for r in rows] == [256 * (k + 1) for k in range(12)]
    acc = EventAccumulator(str((tmp_path / TB_FILE).parent))
    acc.Reload()
    tb = acc.Scalars("mean_return")
    assert [e.step for e in tb] == list(range(12))
    assert [round(e.value, 4) for e in tb] == [round(r["mean_return"], 4) for r in rows]
    assert not any(t.startswith("Perf/") for t in acc.Tags()["scalars"])
    # the files are a pure function of the run
    first = (tmp_path / TB_FILE).read_bytes(), (tmp_path / CURVES_FILE).read_bytes()
    finish(baseline, tmp_path)
    assert ((tmp_path / TB_FILE).read_bytes(), (tmp_path / CURVES_FILE).read_bytes()) == first


def test_adapter_flags_time_outs_not_terminations():
    env = TargetEnv(4, max_episode_steps=2)
    vec = RslVecEnv(env, 0)
    obs = vec.get_observations()
    assert obs["policy"].shape == (4, 3) and obs["policy"].dtype == torch.float32
    far = torch.full((4, 2), -1.0)
    far[:2] = torch.from_numpy(env.target[:2]).float()  # envs 0, 1 on target; 2, 3 far
    env.target[2:] = 0.9  # |0.9 - (-1)|^2 * 2 = 7.2 > 2.5: terminated
    _, rew, dones, extras = vec.step(far)
    assert dones.tolist() == [0, 0, 1, 1]
    assert extras["time_outs"].tolist() == [False, False, False, False]
    _, _, dones, extras = vec.step(far[:, :] * 0 + torch.from_numpy(env.target).float())
    assert dones.tolist() == [1, 1, 0, 0]
    assert extras["time_outs"].tolist() == [True, True, False, False]
    assert extras["log"]["/episode/success"].tolist() == [1.0, 1.0]


def test_settings_validate():
    with pytest.raises(PPOConfigError, match="num_mini_batches"):
        PPOParams(num_envs=3, num_steps_per_env=5, num_mini_batches=4)
    with pytest.raises(PPOConfigError):
        PPOParams(gamma=1.5)
