"""Observation terms: the frozen Task-B policy reads the composite scene as FixtureEnv."""

import mujoco
import numpy as np
import pytest

from stages.compose.terms import phase, stabilizer_obs, task_b_obs
from stages.primitives.task_b import ENVS
from tests.stages.compose.cenv_fixtures import compose_inputs, world  # noqa: F401

pytestmark = pytest.mark.slow  # uses the decompose/held-state fixture


def test_task_b_observation_has_fixture_envs_layout(world):  # noqa: F811
    cs = world.scene
    env = ENVS["PushButton"](world.scene_cfg)
    env.reset(np.random.default_rng(3))
    model = cs.model_copy()
    data = mujoco.MjData(model)
    # the hand where FixtureEnv's is, the fixture at its pose, the object out of the way
    s_env, s = env.scene, cs.scene
    data.qpos[s.wrist_qpos_adr] = env.data.qpos[s_env.wrist_qpos_adr]
    data.qpos[s.finger_qpos_adr] = env.data.qpos[s_env.finger_qpos_adr]
    data.qpos[cs.fixture_qadr] = env.q
    data.qpos[s.object_qpos_adr : s.object_qpos_adr + 3] = (1.0, 1.0, 1.0)
    data.qpos[s.object_qpos_adr + 3] = 1.0
    cs.place_fixture(model, data, env.pose)
    assert np.allclose(task_b_obs(cs, data), env.observation(), atol=1e-12)


def test_stabilizer_observation_layout(world):  # noqa: F811
    from stages.compose.vec_env import CompositeVecEnv

    pool = CompositeVecEnv(world, 1)
    pool.restore(0, 0)
    p = len(pool.preserved)
    prev_u, base = np.full(p, 0.5), np.arange(28.0)
    obs = stabilizer_obs(
        pool.cs, pool.datas[0], pool.preserved, prev_u, base, phase(True, 9.0), 0.05
    )
    assert obs.shape == (4 * p + 53,)
    d, s = pool.datas[0], pool.cs.scene
    assert np.array_equal(obs[:p], d.qpos[s.finger_qpos_adr[pool.preserved]])
    assert np.allclose(obs[2 * p : 2 * p + 3], pool.held_pos[0])  # object in the palm frame
    assert np.array_equal(obs[-(p + 30) : -30], prev_u) and np.array_equal(obs[-30:-2], base)
    assert tuple(obs[-2:]) == (1.0, 1.0)  # in the transition; the clock saturates at 3 s
    contacts = obs[2 * p + 18 : 2 * p + 23]
    assert set(np.unique(contacts)) <= {0.0, 1.0} and contacts.sum() >= 2  # a held grasp


def test_task_b_view_shows_the_policys_own_targets_on_the_hidden_joints_only(world):  # noqa: F811
    from stages.compose.terms import TaskBView
    from stages.compose.vec_env import CompositeVecEnv

    pool = CompositeVecEnv(world, 2)
    pool.restore(0, 0)
    pool.restore(1, 1)
    d, hidden = pool.datas[0], pool.preserved
    assert 0 < len(hidden) < 22
    measured = TaskBView(pool.open_q, hidden, pool.lo, pool.hi, 2, "measured")
    np.testing.assert_array_equal(measured.obs(pool.cs, d, 0), task_b_obs(pool.cs, d))
    view = TaskBView(pool.open_q, hidden, pool.lo, pool.hi, 2, "commanded")
    view.start(0)
    view.start(1)
    truth = task_b_obs(pool.cs, d)
    o = view.obs(pool.cs, d, 0)
    shown = np.zeros(33, dtype=bool)
    shown[6 + hidden] = True
    np.testing.assert_array_equal(o[~shown], truth[~shown])  # wrist, owned fingers, fixture
    np.testing.assert_array_equal(o[6 + hidden], pool.open_q[hidden])  # Task B's start pose
    assert not np.allclose(truth[6 + hidden], pool.open_q[hidden])  # the grasp is not open
    a = np.full(28, 50.0)  # out of every range: shown clipped, only in env 0
    view.commanded(0, a)
    np.testing.assert_array_equal(view.obs(pool.cs, d, 0)[6 + hidden], pool.hi[6 + hidden])
    np.testing.assert_array_equal(view.obs(pool.cs, d, 1)[6 + hidden], pool.open_q[hidden])
    view.start(0)  # a new episode shows the start pose again
    np.testing.assert_array_equal(view.obs(pool.cs, d, 0)[6 + hidden], pool.open_q[hidden])
    none = TaskBView(pool.open_q, (), pool.lo, pool.hi, 2, "commanded")  # Task B owns all
    none.commanded(0, a)
    np.testing.assert_array_equal(none.obs(pool.cs, d, 0), truth)
    with pytest.raises(ValueError, match="valid: measured, commanded"):
        TaskBView(pool.open_q, hidden, pool.lo, pool.hi, 2, "open")


def test_held_offsets_and_displacement_measure_the_object_in_the_palm_frame(world):  # noqa: F811
    """The displacement alone (the drop check's) is offsets()'s, bit for bit; both measure the
    object's move in the palm frame (a palm-fixed shift of the object by 2 cm reads 2 cm, a
    shift of hand and object together reads 0); the stabilizer observation built from given
    object terms is the one built from the data."""
    from stages.compose.terms import object_terms
    from stages.compose.vec_env import CompositeVecEnv

    pool = CompositeVecEnv(world, 1)
    pool.restore(0, 0)
    m, d, s = pool.models[0], pool.datas[0], pool.cs.scene
    assert pool.offsets(0) == (0.0, 0.0) and pool.displacement(0) == 0.0 and pool.retained(0)
    palm = d.xmat[s.palm_body_id].reshape(3, 3)
    adr = s.object_qpos_adr
    d.qpos[adr : adr + 3] += palm @ np.array([0.0, 0.02, 0.0])  # 2 cm along the palm's y
    mujoco.mj_kinematics(m, d)
    disp, rot = pool.offsets(0)
    assert disp == pool.displacement(0) and abs(disp - 0.02) < 1e-9 and rot < 1e-9
    d.qpos[adr : adr + 3] += palm @ np.array([0.04, 0.0, 0.0])  # 4.5 cm: still held
    mujoco.mj_kinematics(m, d)
    assert pool.displacement(0) == pool.offsets(0)[0] and pool.retained(0)
    d.qpos[adr : adr + 3] += palm @ np.array([0.02, 0.0, 0.0])  # sqrt(0.06^2 + 0.02^2) > 5 cm
    mujoco.mj_kinematics(m, d)
    assert abs(pool.displacement(0) - np.hypot(0.06, 0.02)) < 1e-9 and not pool.retained(0)
    pool.restore(0, 1)
    mujoco.mj_step(m, d, nstep=5)
    args = (pool.cs, d, pool.preserved, np.zeros(len(pool.preserved)), np.zeros(28))
    args = (*args, phase(False, 0.1), 0.05)
    assert np.array_equal(stabilizer_obs(*args), stabilizer_obs(*args, object_terms(pool.cs, d)))
