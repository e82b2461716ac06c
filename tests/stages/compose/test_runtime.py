"""The runtime composition: S_A·S_B success, records, reproducibility over num_envs."""

import numpy as np
import pytest

from stages.compose.runtime import (
    FAILURE_MODES,
    RECORD_FIELDS,
    composite_success,
    run_composite,
)
from stages.primitives.config import PrimitivesConfig, SkillEnvParams
from stages.primitives.policy import FlowSkillPolicy, SkillFlowConfig, SkillFlowNet
from stages.primitives.skill import SkillError
from tests.stages.compose.cenv_fixtures import compose_inputs, world  # noqa: F401


def test_success_is_the_product_not_either_alone():
    assert composite_success(True, True)
    assert not composite_success(True, False)  # Task A kept, Task B not done
    assert not composite_success(False, True)  # Task B done, object dropped
    assert not composite_success(False, False)


def _random_policy(name: str, obs_dim: int) -> FlowSkillPolicy:
    cfg = SkillFlowConfig(obs_dim=obs_dim, action_dim=28, width=32, depth=1)
    net = SkillFlowNet(cfg)
    rng = np.random.default_rng(0)
    net.fit_normalization(
        {"obs": rng.normal(size=(32, 2, obs_dim)), "actions": 0.01 * rng.normal(size=(32, 8, 28))}
    )
    return FlowSkillPolicy(name, net, 0, 2, True, 0.0)


@pytest.mark.slow
def test_records_are_consistent_and_do_not_depend_on_num_envs(world):  # noqa: F811
    w = world._replace(
        policy_a=_random_policy("GraspBall", 37), policy_b=_random_policy("PushButton", 33)
    )
    cfg = PrimitivesConfig(env=SkillEnvParams(max_steps=6))
    one = run_composite(w, "Decomp.", [4, 0, 2], 3, cfg, num_envs=1)
    three = run_composite(w, "Decomp.", [4, 0, 2], 3, cfg, num_envs=3)
    assert one == three
    assert [r["rollout"] for r in one] == [4, 0, 2]
    for r in one:
        assert set(r) == set(RECORD_FIELDS)
        assert r["failure_mode"] in FAILURE_MODES
        assert r["success"] == (r["retained_throughout"] and r["task_b_success"])
        # an untrained Task-A policy does not hold the ball in 6 steps
        assert r["failure_mode"] == "init_fail" and not r["init_ok"] and not r["success"]
        assert r["task_a_steps"] == 6 and r["task_b_steps"] == 0


def test_a_row_without_its_residual_policy_is_refused(world):  # noqa: F811
    cfg = PrimitivesConfig()
    with pytest.raises(SkillError, match="method Ours-ZS needs a Task-A stabilizer"):
        run_composite(world, "Ours-ZS", [0], 0, cfg)
    with pytest.raises(SkillError, match="needs the pair's base policies"):
        run_composite(world, "Decomp.", [0], 0, cfg)


@pytest.mark.slow
def test_compose_actions_per_row(world):  # noqa: F811
    from stages.compose.runtime import ResidualBounds, compose_actions
    from stages.compose.synthesis import METHODS
    from stages.compose.vec_env import CompositeVecEnv

    pool = CompositeVecEnv(world, 2)
    pool.restore(0, 0)
    pool.restore(1, min(1, world.library.size - 1))
    rng = np.random.default_rng(0)
    a_b = rng.normal(size=(2, 28))
    pres, owned = 6 + pool.preserved, np.flatnonzero(pool.m_b)
    bounds = ResidualBounds()
    u_a = np.full((2, len(pres)), 1.0)
    u_b = np.full((2, len(owned)), -1.0)
    out, base = compose_actions(pool, [0, 1], METHODS["Ours"], a_b, u_b, u_a, bounds)
    # Task B (with its residual) on its dims only, the stabilizer on the preserved ones
    assert np.allclose(
        out[:, pres], np.clip(pool.q_hold[:, pres] + 0.15, pool.lo[pres], pool.hi[pres])
    )
    beta = bounds.task_b(owned, 28)[owned]
    assert np.allclose(out[:, owned], a_b[:, owned] - beta)
    assert np.array_equal(base[:, pres], pool.q_hold[:, pres])
    out, _ = compose_actions(pool, [0, 1], METHODS["Frozen"], a_b, None, None, bounds)
    assert np.array_equal(out, a_b)  # no masks: Task B writes everything
    out, _ = compose_actions(pool, [0, 1], METHODS["Decomp."], a_b, None, None, bounds)
    assert np.array_equal(out[:, pres], pool.q_hold[:, pres])
    assert np.array_equal(out[:, owned], a_b[:, owned])
    out, _ = compose_actions(pool, [0, 1], METHODS["-Mask"], a_b, None, None, bounds)
    assert np.allclose(out[:, 6:], 0.5 * (pool.q_hold[:, 6:] + a_b[:, 6:]))
    assert np.array_equal(out[:, :6], a_b[:, :6])
    # FullRes.: a residual on all 28 dims, its own (wider) finger bound, the wrist's as Ours'
    wide = ResidualBounds(fingers=0.2, fingers_full=0.9)
    out, _ = compose_actions(pool, [0, 1], METHODS["FullRes."], a_b, np.ones((2, 28)), None, wide)
    assert np.allclose(out[:, 6:], a_b[:, 6:] + 0.9)
    assert np.allclose(out[:, :3], a_b[:, :3] + 0.02)
    assert np.allclose(out[:, 3:6], a_b[:, 3:6] + 0.1)
    out, _ = compose_actions(pool, [0, 1], METHODS["Ours"], a_b, u_b, u_a, wide)
    assert np.allclose(out[:, owned[owned >= 6]], a_b[:, owned[owned >= 6]] - 0.2)


@pytest.mark.slow
def test_policies_trained_on_other_masks_touch_only_the_rows_dims(world):  # noqa: F811
    from stages.compose.runtime import (
        ResidualBounds,
        compose_actions,
        residual_dims,
        stabilizer_joints,
    )
    from stages.compose.synthesis import METHODS
    from stages.compose.vec_env import CompositeVecEnv

    pool = CompositeVecEnv(world, 1)  # the pair's mask 00101: rf and th preserved
    pool.restore(0, 0)
    a_b = np.random.default_rng(1).normal(size=(1, 28))
    joints = stabilizer_joints(pool, "11111")  # a stabilizer trained on every finger
    assert len(joints) == 22
    out, _ = compose_actions(
        pool, [0], METHODS["Ours-ZS"], a_b, None, np.ones((1, 22)), ResidualBounds(), joints
    )
    owned = np.flatnonzero(pool.m_b)
    assert np.array_equal(out[:, owned], a_b[:, owned])  # released joints stay Task B's
    pres = 6 + pool.preserved
    assert np.all(out[0, pres] > pool.q_hold[0, pres] - 1e-12)
    # −Finger: every finger Task A's; the pair's residual (19 dims) corrects the wrist only
    fin = CompositeVecEnv(world, 1, finger_mask="11111")
    fin.restore(0, 0)
    dims = residual_dims(fin, "masked", "00101")
    assert len(dims) == 19
    out, _ = compose_actions(
        fin, [0], METHODS["-Finger"], a_b, np.ones((1, 19)), None, ResidualBounds(), None, dims
    )
    assert np.allclose(out[0, :3], a_b[0, :3] + 0.02)
    assert np.array_equal(out[0, 6:], fin.q_hold[0, 6:])
