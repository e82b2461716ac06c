"""Tests of the Task-B skill environments and their scripted experts
(stages.primitives.task_b, task_b_env, task_b_experts)."""

from types import SimpleNamespace

import numpy as np
import pytest

from stages.primitives import registry, task_b
from stages.primitives.fixtures import PoseRange
from stages.primitives.skill import SkillEnv, SkillError
from stages.primitives.task_b_env import FixtureEnv
from stages.sim.scene import SimParams, TableParams

SKILLS = tuple(task_b.ENVS)
RESET_REASON = {
    "OpenDoor": "door_closed",
    "PushButton": "not_pressed",
    "OpenMicrowave": "latched",
    "TurnOnSwitch": "switch_off",
}


@pytest.fixture(scope="module")
def envs() -> dict[str, FixtureEnv]:
    return {skill: task_b.ENVS[skill](None) for skill in SKILLS}


def test_the_four_skills_are_registered():
    assert SKILLS == ("OpenDoor", "PushButton", "OpenMicrowave", "TurnOnSwitch")
    assert set(task_b.EXPERTS) == set(SKILLS)
    for skill in SKILLS:
        assert registry.env_factory(skill) is task_b.ENVS[skill]
        assert registry.expert_class(skill) is task_b.EXPERTS[skill]


@pytest.mark.parametrize("skill", SKILLS)
def test_reset_is_not_a_success_and_is_reproducible(envs, skill):
    env = envs[skill]
    assert isinstance(env, SkillEnv) and env.task == "B" and env.action_dim == 28
    obs = env.reset(np.random.default_rng(7))
    assert obs.shape == (env.obs_dim,) == (33,)
    assert np.all(np.isfinite(obs))
    assert not env.success() and env.progress() < 0.01
    assert env.failure_reason() == RESET_REASON[skill]
    pose, state = env.pose.copy(), env.data.qpos.copy()
    again = env.reset(np.random.default_rng(7))
    np.testing.assert_array_equal(again, obs)
    np.testing.assert_array_equal(env.pose, pose)
    np.testing.assert_array_equal(env.data.qpos, state)
    env.reset(np.random.default_rng(8))
    assert not np.array_equal(env.pose, pose)


@pytest.mark.parametrize("skill", SKILLS)
def test_randomized_pose_stays_in_its_range_and_moves_the_fixture(envs, skill):
    env = envs[skill]
    lo = np.array([r[0] for r in env.poses])
    hi = np.array([r[1] for r in env.poses])
    rng = np.random.default_rng(0)
    sites = []
    for _ in range(16):
        env.reset(rng)
        assert np.all(env.pose >= lo) and np.all(env.pose <= hi)
        root = env.scene.fixture_body_ids[0]
        np.testing.assert_allclose(env.data.xpos[root][:2], env.pose[:2], atol=1e-12)
        sites.append(env.site_pos())
    assert np.ptp(np.array(sites)[:, :2], axis=0).min() > 0.01  # the action site really moves


@pytest.mark.parametrize("skill", SKILLS)
def test_expert_succeeds_on_a_fixed_seed_with_monotone_progress(envs, skill):
    env, expert = envs[skill], task_b.EXPERTS[skill]()
    env.reset(np.random.default_rng(11))
    expert.reset(env)
    progress = [env.progress()]
    while not env.done():
        env.step(expert.act(env))
        progress.append(env.progress())
    assert env.success(), env.failure_reason()
    assert env.failure_reason() == "" and env.t < env.max_steps
    assert progress[-1] == 1.0
    assert np.diff(progress).min() > -0.05  # monotone up to contact jitter
    assert [w.number for w in env.data.warning][:3] == [0, 0, 0]  # no inertia/qacc/contact warnings


def test_holding_still_does_not_succeed(envs):
    env = envs["OpenMicrowave"]
    env.reset(np.random.default_rng(1))
    hold = np.concatenate(
        [env.data.qpos[env.scene.wrist_qpos_adr], env.data.qpos[env.scene.finger_qpos_adr]]
    )
    for _ in range(50):
        env.step(hold)
    assert not env.success() and env.failure_reason() == "latched"


def _cfg(table: TableParams):
    return SimpleNamespace(
        hand="dexforge_right", table=SimpleNamespace(params=lambda: table),
        sim=SimpleNamespace(params=SimParams),
    )  # fmt: skip


def test_out_of_reach_overlapping_and_off_table_poses_are_one_line_errors():
    at = lambda x, y: PoseRange(x=(x, x), y=(y, y), yaw=(0.0, 0.0))  # noqa: E731
    big = _cfg(TableParams(size=(2.0, 2.0)))
    with pytest.raises(SkillError, match="out of the hand's reach") as err:
        task_b.ENVS["PushButton"](big, poses=at(0.9, 0.0))
    assert "\n" not in str(err.value) and str(err.value).startswith("PushButton: fixture pose")
    with pytest.raises(SkillError, match="out of the hand's reach"):
        task_b.ENVS["OpenDoor"](big, poses=PoseRange(x=(0.0, 0.1), y=(-0.7, 0.0), yaw=(0, 0)))
    with pytest.raises(SkillError, match="overlaps the hand's start pose"):
        task_b.ENVS["OpenMicrowave"](None, poses=at(-0.3, -0.1))
    with pytest.raises(SkillError, match="off the table"):
        task_b.ENVS["PushButton"](None, poses=PoseRange(x=(0.0, 0.5), y=(0, 0), yaw=(0, 0)))
    # the table's far corner is reachable, and the default ranges pass
    task_b.ENVS["PushButton"](big, poses=at(0.35, -0.35))


def test_pose_ranges_from_params():
    env = task_b.ENVS["PushButton"](None, poses={"x": [0.0, 0.01], "y": [0.0, 0.0], "yaw": [0, 1]})
    assert env.poses == PoseRange(x=(0.0, 0.01), y=(0.0, 0.0), yaw=(0.0, 1.0))
    with pytest.raises(SkillError, match="unknown pose range keys \\['z'\\]"):
        task_b.ENVS["PushButton"](None, poses={"x": [0, 0], "y": [0, 0], "yaw": [0, 0], "z": 1})
    with pytest.raises(SkillError, match="poses must be \\(low, high\\) ranges"):
        task_b.ENVS["PushButton"](None, poses=[[0, 0.1], [0, 0]])
    with pytest.raises(SkillError, match="pose range yaw must be finite"):
        task_b.ENVS["PushButton"](None, poses=[[0, 0.1], [0, 0], [1, 0]])


def test_bad_settings_and_actions_are_one_line_errors(envs):
    with pytest.raises(SkillError, match="unknown settings \\['speed'\\]; valid: poses"):
        task_b.ENVS["OpenDoor"](None, speed=2)
    with pytest.raises(SkillError, match="control_dt"):
        task_b.ENVS["OpenDoor"](None, control_dt=0.003)
    with pytest.raises(SkillError, match="unknown skill 'OpenWindow'; valid: .*OpenDoor"):
        registry.env_factory("OpenWindow")
    with pytest.raises(SkillError, match="action must have shape \\(28,\\)"):
        envs["OpenDoor"].step(np.zeros(27))
