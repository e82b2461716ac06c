"""DART demonstrations and the success interval."""

import numpy as np
import pytest

from stages.held.skills import get_skill
from stages.primitives import registry
from stages.primitives.demos import dart_sigma, expert_episode, wilson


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
