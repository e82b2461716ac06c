"""The pair's inputs, the environment pool and the stabilizer environment."""

import json

import numpy as np
import pytest

from stages.compose.protocol import ResidualEnv
from stages.compose.residual_envs import StabilizerEnv
from stages.compose.vec_env import CompositeVecEnv, load_pair
from stages.primitives.skill import SkillError
from stages.release.reader import MaskFileError
from stages.sim.hand_spec import load_hand_spec
from tests.stages.compose.cenv_fixtures import compose_inputs, world, write_mask  # noqa: F401


def _load(compose_inputs, gathered=None, task_a="GraspBall", task_b="PushButton"):  # noqa: F811
    scene_cfg, objects, shard, default = compose_inputs
    return load_pair(
        task_a,
        task_b,
        scene_cfg=scene_cfg,
        object_dirs=objects,
        held_dirs=[shard],
        held_source="ik",
        release_gathered=gathered or default,
        primitives_dirs=None,
    )


def test_bad_inputs_are_one_line_errors(compose_inputs, tmp_path):  # noqa: F811
    with pytest.raises(ValueError, match="unknown Task-A skill .GraspCube."):
        _load(compose_inputs, task_a="GraspCube")
    with pytest.raises(SkillError, match="unknown Task-B skill 'OpenWindow'"):
        _load(compose_inputs, task_b="OpenWindow")
    with pytest.raises(MaskFileError, match="no mask of pair GraspBall\\+PushButton"):
        _load(compose_inputs, gathered=tmp_path / "none")
    path = write_mask(tmp_path, "GraspBall", "PushButton", "00101")
    doc = json.loads(path.read_text())
    doc["action_layout"] = doc["action_layout"][6:]  # a layout without the wrist
    path.write_text(json.dumps(doc))
    with pytest.raises(MaskFileError, match="action_layout has 22 entries") as err:
        _load(compose_inputs, gathered=tmp_path)
    assert "\n" not in str(err.value)
    write_mask(tmp_path, "GraspBall", "PushButton", "00101")
    doc = json.loads(path.read_text())
    doc["task_b_action_mask"][0] = 0  # Task B without the wrist's first dimension
    path.write_text(json.dumps(doc))
    with pytest.raises(MaskFileError, match="not the expansion of mask '00101'"):
        _load(compose_inputs, gathered=tmp_path)
    path.write_text("{not json")
    with pytest.raises(MaskFileError, match="malformed mask file"):
        _load(compose_inputs, gathered=tmp_path)


def test_pool_ownership_follows_the_mask(world):  # noqa: F811
    pool = CompositeVecEnv(world, 2)
    hand = load_hand_spec("dexforge_right")
    assert pool.finger_mask == "00101"
    rf_th = [j for f in ("rf", "th") for j in hand.finger_joint_indices(f)]
    assert sorted(pool.preserved.tolist()) == sorted(rf_th)
    assert np.all(pool.m_b[:6]) and not np.any(pool.m_a & pool.m_b)
    full = CompositeVecEnv(world, 1, finger_mask="11111")
    assert len(full.released) == 0 and np.array_equal(np.flatnonzero(full.m_b), np.arange(6))


@pytest.mark.slow
def test_stabilizer_env_protocol_bounds_and_auto_reset(world):  # noqa: F811
    env = StabilizerEnv(world, 2, beta=0.1, max_episode_steps=30, transition_steps=5)
    assert isinstance(env, ResidualEnv)
    obs = env.reset(0)
    assert obs.shape == (2, env.obs_dim) and env.obs_dim == 4 * env.act_dim + 53
    pres = 6 + env.pool.preserved
    q_hold = env.pool.q_hold.copy()
    ends = 0
    rng = np.random.default_rng(0)
    for _ in range(40):
        u = rng.normal(0, 50, (2, env.act_dim))
        r = env.step(u)
        assert r.obs.shape == (2, env.obs_dim) and np.isfinite(r.obs).all()
        assert r.info["final_obs"].shape == (2, env.obs_dim)
        for i in range(2):
            ctrl = env.pool.datas[i].ctrl[env.pool.cs.scene.actuator_ids][pres]
            if not (r.terminated[i] or r.truncated[i]):  # the command stays within q_hold +- beta
                assert np.all(np.abs(ctrl - env.pool.q_hold[i, pres]) <= 0.1 + 1e-9)
        ends += int(r.terminated.sum() + r.truncated.sum())
        for k in ("reward/pos", "reward/res", "reward/drop"):
            assert r.info[k].shape == (2,)
        assert np.allclose(
            r.reward, sum(v for k, v in r.info.items() if k.startswith("reward/")), atol=1e-5
        )
    assert ends >= 2  # every environment ended at least one episode (30 steps) and went on
    assert q_hold.shape == env.pool.q_hold.shape
    # the same seed gives the same episodes
    again = StabilizerEnv(world, 2, beta=0.1, max_episode_steps=30, transition_steps=5)
    assert np.array_equal(again.reset(0), obs)


class _Zero:
    """A residual policy that never corrects (the protocol's shape)."""

    def __init__(self, obs_dim, act_dim):
        self.obs_dim, self.act_dim = obs_dim, act_dim

    def act(self, obs):
        return np.zeros((len(obs), self.act_dim))


@pytest.mark.slow
@pytest.mark.parametrize("full", [False, True])
def test_task_b_residual_env_masked_and_full(world, full):  # noqa: F811
    from stages.compose.task_b_env import TaskBResidualEnv
    from tests.stages.compose.test_runtime import _random_policy

    w = world._replace(policy_b=_random_policy("PushButton", 33))
    stab = _Zero(4 * 9 + 53, 9)
    env = TaskBResidualEnv(
        w, 2, full=full, stabilizer=stab, max_episode_steps=8, transition_steps=3
    )
    assert isinstance(env, ResidualEnv)
    # masked: the wrist and the released fingers (ff, mf, lf: 13 joints); full: all 28
    assert env.act_dim == (28 if full else 6 + 13)
    obs = env.reset(1)
    assert obs.shape == (2, env.obs_dim) == (2, 33 + 13 + 3 + 5 + env.act_dim + 28)
    pool = env.pool
    assert np.allclose(pool.models[0].body_pos[pool.cs.fixture_root][2], pool.cs.table.height)
    ended = 0
    for _ in range(10):
        r = env.step(np.ones((2, env.act_dim)))
        assert r.obs.shape == obs.shape and np.isfinite(r.reward).all()
        ended += int((r.terminated | r.truncated).sum())
        total = sum(v for k, v in r.info.items() if k.startswith("reward/"))
        assert np.allclose(r.reward, total, atol=1e-5)
    assert ended >= 2
    with pytest.raises(SkillError, match="the stabilizer acts on 3 joints"):
        TaskBResidualEnv(w, 1, stabilizer=_Zero(65, 3))
