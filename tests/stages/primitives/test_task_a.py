"""Task-A skill environments and their scripted experts."""

import numpy as np
import pytest

from stages.held.skills import get_skill
from stages.primitives import registry
from stages.primitives.demos import expert_episode
from stages.primitives.skill import SkillError
from stages.primitives.task_a_env import OBS_DIM
from tests.stages.primitives.conftest import TASK_A


def make(name, decomposed, scene_cfg, held, **kw):
    obj = decomposed[1][get_skill(name).object_id]
    return registry.env_factory(name)(scene_cfg, object_dir=obj, references=held[1][name], **kw)


@pytest.mark.slow
@pytest.mark.parametrize("name", TASK_A)
def test_expert_lifts_and_holds_on_a_fixed_seed(name, decomposed, scene_cfg, held):
    env = make(name, decomposed, scene_cfg, held)
    expert = registry.expert_class(name)()
    obs = env.reset(np.random.default_rng(3))
    assert obs.shape == (OBS_DIM,) and env.obs_dim == OBS_DIM
    assert not env.success() and env.failure_reason() == "not_grasped"
    assert env.progress() == pytest.approx(0.0, abs=1e-3)
    ep = expert_episode(env, expert, np.random.default_rng(3))
    assert ep.success, ep.failure_reason
    assert env.success() and env.failure_reason() == ""
    assert env.height() >= 0.7 * env.skill.lift_height
    if env.skill.tilt:
        assert env.tilt() >= 0.7 * env.skill.tilt
    assert ep.time_to_success > 1.0  # it had to reach, close and lift first
    assert ep.steps < env.max_steps


def test_reset_randomizes_the_object_within_its_range(decomposed, scene_cfg, held):
    env = make("GraspBall", decomposed, scene_cfg, held, object_range=(0.03, 0.01))
    offsets = []
    for seed in range(6):
        env.reset(np.random.default_rng(seed))
        offsets.append(env.object_offset.copy())
        assert not env.success()
    offsets = np.array(offsets)
    assert np.all(np.abs(offsets[:, 0]) <= 0.03) and np.all(np.abs(offsets[:, 1]) <= 0.01)
    assert np.ptp(offsets[:, 0]) > 0.01
    env.reset(np.random.default_rng(1))
    a = env.observation()
    env.reset(np.random.default_rng(1))
    np.testing.assert_array_equal(a, env.observation())


def test_unknown_skill_and_missing_settings_are_one_line_errors(decomposed, scene_cfg, held):
    with pytest.raises(SkillError, match="unknown skill 'GraspBal'") as e:
        registry.env_factory("GraspBal")
    assert "\n" not in str(e.value) and "GraspBall" in str(e.value)
    with pytest.raises(SkillError, match="references"):
        registry.env_factory("PickCan")(scene_cfg, object_dir=decomposed[1]["can_small"])
    with pytest.raises(SkillError, match="references must be"):
        registry.env_factory("PickCan")(
            scene_cfg, object_dir=decomposed[1]["can_small"], references=np.zeros((0, 28))
        )


def test_the_kept_step_verdict_equals_a_fresh_one_and_a_reset_drops_it(decomposed, scene_cfg, held):
    env = make("GraspBall", decomposed, scene_cfg, held)
    expert = registry.expert_class("GraspBall")()
    env.reset(np.random.default_rng(3))
    expert.reset(env)
    reasons = set()
    for _ in range(60):
        env.step(expert.act(env))
        kept = env.failure_reason()
        env._verdict = None  # what the state says now, computed again
        assert kept == env.failure_reason()
        reasons.add(kept)
    assert len(reasons) >= 2  # the verdict changed along the episode (a grasp, a lift)
    env.step(expert.act(env))
    env.reset(np.random.default_rng(4))  # same t as a fresh episode's: no stale verdict
    assert env.t == 0 and env.failure_reason() == "not_grasped"
