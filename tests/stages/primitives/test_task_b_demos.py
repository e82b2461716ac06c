"""Tests of the DART noise-injection rollouts (stages.primitives.demos) on a Task-B skill."""

import numpy as np
import pytest

from stages.primitives import task_b
from stages.primitives.demos import dart_sigma, expert_episode

SIGMA = (0.004, 0.02, 0.05)  # wrist translation [m], wrist rotation [rad], finger joints [rad]


def _rngs(seed: int):
    return [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2)]


@pytest.fixture(scope="module")
def env():
    return task_b.ENVS["PushButton"](None)


def test_clean_rollout_executes_the_labels_and_succeeds(env):
    ep = expert_episode(env, task_b.EXPERTS["PushButton"](), _rngs(5)[0])
    assert ep.success and ep.failure_reason == ""
    T = ep.steps
    assert ep.obs.shape == (T + 1, env.obs_dim) and ep.executed.shape == (T, env.action_dim)
    np.testing.assert_array_equal(ep.executed, ep.labels)
    assert ep.progress == 1.0


def test_noisy_rollout_records_clean_labels_and_is_reproducible(env):
    expert = task_b.EXPERTS["PushButton"]()
    sigma = dart_sigma(env.action_dim, *SIGMA)

    def run(seed):
        pose_rng, noise_rng = _rngs(seed)
        return expert_episode(env, expert, pose_rng, sigma, noise_rng)

    a, b = run(5), run(5)
    for x, y in zip(a[:3], b[:3], strict=True):
        np.testing.assert_array_equal(x, y)
    assert a.success
    noise = a.executed - a.labels
    # executed = label + noise of the stated size per group; labels are the expert's, not noisy
    assert 0.5 * SIGMA[0] < noise[:, :3].std() < 1.5 * SIGMA[0]
    assert 0.5 * SIGMA[2] < noise[:, 6:].std() < 1.5 * SIGMA[2]
    replay = task_b.EXPERTS["PushButton"]()
    env.reset(_rngs(5)[0])
    replay.reset(env)
    np.testing.assert_array_equal(replay.act(env), a.labels[0])
    # another seed: another episode
    c = run(6)
    assert not np.array_equal(c.obs[0], a.obs[0])


@pytest.mark.slow
@pytest.mark.parametrize("skill", tuple(task_b.ENVS))
def test_experts_recover_from_dart_noise_on_randomized_episodes(skill):
    env, expert = task_b.ENVS[skill](None), task_b.EXPERTS[skill]()
    sigma = dart_sigma(env.action_dim, *SIGMA)
    episodes = []
    for seed in range(100, 112):
        pose_rng, noise_rng = _rngs(seed)
        episodes.append(expert_episode(env, expert, pose_rng, sigma, noise_rng))
    assert sum(e.success for e in episodes) >= 11, [e.failure_reason for e in episodes]
