"""Tests of the DART noise-injection rollouts (stages.primitives.demos) on a Task-B skill."""

import numpy as np
import pytest

from stages.primitives import task_b
from stages.primitives.demos import CLEAN, Noise, rollout
from stages.primitives.skill import SkillError

NOISE = Noise(wrist_pos=0.004, wrist_rot=0.02, fingers=0.05)


@pytest.fixture(scope="module")
def env():
    return task_b.ENVS["PushButton"](None)


def test_clean_rollout_executes_the_labels_and_succeeds(env):
    ep = rollout(env, task_b.EXPERTS["PushButton"](), seed=5, noise=CLEAN)
    assert ep.success and ep.failure_reason == ""
    T = len(ep.labels)
    assert ep.obs.shape == (T, env.obs_dim) and ep.executed.shape == (T, env.action_dim)
    np.testing.assert_array_equal(ep.executed, ep.labels)
    assert ep.progress[-1] == 1.0 and ep.progress.shape == (T,)


def test_noisy_rollout_records_clean_labels_and_is_reproducible(env):
    expert = task_b.EXPERTS["PushButton"]()
    a = rollout(env, expert, seed=5, noise=NOISE)
    b = rollout(env, expert, seed=5, noise=NOISE)
    for x, y in zip(a[:4], b[:4], strict=True):
        np.testing.assert_array_equal(x, y)
    assert a.success
    noise = a.executed - a.labels
    # executed = label + noise of the stated size per group; labels are the expert's, not noisy
    assert 0.5 * 0.004 < noise[:, :3].std() < 1.5 * 0.004
    assert 0.5 * 0.05 < noise[:, 6:].std() < 1.5 * 0.05
    replay = task_b.EXPERTS["PushButton"]()
    env.reset(np.random.default_rng(np.random.SeedSequence(5).spawn(2)[0]))
    replay.reset(env)
    np.testing.assert_array_equal(replay.act(env), a.labels[0])
    # another seed: another episode
    c = rollout(env, expert, seed=6, noise=NOISE)
    assert not np.array_equal(c.obs[0], a.obs[0])


def test_negative_noise_is_a_one_line_error(env):
    with pytest.raises(SkillError, match="noise standard deviations must be finite and >= 0"):
        rollout(env, task_b.EXPERTS["PushButton"](), seed=0, noise=Noise(fingers=-0.1))


@pytest.mark.slow
@pytest.mark.parametrize("skill", tuple(task_b.ENVS))
def test_experts_recover_from_dart_noise_on_randomized_episodes(skill):
    env, expert = task_b.ENVS[skill](None), task_b.EXPERTS[skill]()
    episodes = [rollout(env, expert, seed, NOISE) for seed in range(100, 112)]
    assert sum(e.success for e in episodes) >= 11, [e.failure_reason for e in episodes]
