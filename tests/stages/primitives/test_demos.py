"""DART demonstrations and the success interval."""

import numpy as np
import pytest

from stages.held.skills import get_skill
from stages.primitives import registry
from stages.primitives.demos import dart_sigma, expert_episode, rollout, wilson


def test_dart_executes_noisy_actions_and_labels_the_clean_ones(decomposed, scene_cfg, held):
    env = registry.env_factory("GraspBall")(
        scene_cfg,
        object_dir=decomposed[1][get_skill("GraspBall").object_id],
        references=held[1]["GraspBall"],
        max_steps=30,
    )
    expert = registry.expert_class("GraspBall")()
    clean = expert_episode(env, expert, np.random.default_rng(5))
    np.testing.assert_array_equal(clean.executed, clean.labels)
    sigma = dart_sigma(env.action_dim, 0.002, 0.01, 0.02)
    noisy = expert_episode(env, expert, np.random.default_rng(5), sigma, np.random.default_rng(9))
    noise = noisy.executed - noisy.labels
    assert noise.shape == (30, env.action_dim)
    assert np.std(noise[:, 6:]) == pytest.approx(0.02, rel=0.25)
    assert np.std(noise[:, :3]) == pytest.approx(0.002, rel=0.35)
    # the labels are the expert's clean actions in the states the noise led to: the early
    # reach labels do not depend on the state, so they equal the clean run's
    np.testing.assert_allclose(noisy.labels[:3, 2:], clean.labels[:3, 2:], atol=1e-12)
    assert len(noisy.obs) == 31


def test_wilson_interval():
    lo, hi = wilson(64, 64)
    assert hi == 1.0 and 0.94 < lo < 0.95
    lo, hi = wilson(32, 64)
    assert lo < 0.5 < hi and hi - lo == pytest.approx(0.24, abs=0.01)
    assert wilson(0, 0) == (0.0, 0.0)


class _Counter:
    """A one-number world: the state counts the steps; success from step ``at`` on."""

    action_dim, control_dt, hold_steps = 2, 0.5, 2

    def __init__(self, at: int, max_steps: int):
        self.at, self.max_steps, self.t = at, max_steps, 0

    def reset(self, rng):
        self.t = 0
        return np.array([0.0])

    def step(self, action):
        self.t += 1
        return np.array([float(self.t)])

    def success(self):
        return self.t >= self.at

    def failure_reason(self):
        return "" if self.success() else "early"

    def progress(self):
        return min(1.0, self.t / self.at)


@pytest.mark.parametrize("tail", [0, 3, 50])
def test_a_demonstration_tail_runs_past_the_held_success_and_keeps_its_time(tail):
    """Success from step 4 on, held after 2 steps (step 5): the episode stops there unless it
    has a tail, which adds steps (up to max_steps = 12) but not a later time to success."""
    env = _Counter(at=4, max_steps=12)
    e = rollout(env, np.random.default_rng(0), lambda obs: np.full(2, float(len(obs))), tail=tail)
    assert e.success and e.failure_reason == ""
    assert e.time_to_success == 4 * 0.5  # the streak began after step 4, whatever the tail
    assert e.steps == min(5 + tail, 12)
    assert len(e.obs) == e.steps + 1 and len(e.labels) == e.steps
    np.testing.assert_array_equal(e.labels[:, 0], np.arange(1, e.steps + 1))


def test_a_tail_does_not_turn_a_failure_into_a_success():
    env = _Counter(at=11, max_steps=11)  # success only on the last step: never held
    e = rollout(env, np.random.default_rng(0), lambda obs: np.zeros(2), tail=5)
    assert not e.success and e.steps == 11 and e.failure_reason == "not_held"


def test_wilson_is_scipys_interval_to_the_bit():
    from scipy.stats import binomtest

    for n in range(1, 41):
        for k in range(n + 1):
            ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
            assert wilson(k, n) == (float(ci.low), float(ci.high)), (k, n)
