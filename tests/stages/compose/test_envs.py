"""The stages' bridge to the residual environments (stages.compose.envs) on a real held-state
library and mask (cenv's fixtures): the stabilizer trains on the pair's preserved fingers and
resumes exactly; a Task-B residual's environment runs the stabilizer it is given."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from stages.compose.config import EnvParams
from stages.compose.envs import ComposeInputError, EnvSource, env_meta, make_residual_env
from stages.compose.ppo import PPOParams, train
from stages.compose.residual import NETWORK_KEYS, TrainedResidual, _network
from tests.stages.compose.cenv_fixtures import compose_inputs  # noqa: F401
from tests.stages.compose.test_runtime import _random_policy

pytestmark = pytest.mark.slow

NET = {"hidden_dims": [64, 64], "activation": "elu", "obs_normalization": True, "init_std": 0.5}


def _source(compose_inputs, primitives=()):  # noqa: F811
    scene_cfg, objects, shard, gathered = compose_inputs
    env = EnvParams(stabilizer_episode_steps=12, task_b_episode_steps=12, transition_steps=4)
    return EnvSource(
        "GraspBall",
        "PushButton",
        ("PushButton",),
        scene_cfg,
        objects,
        (shard,),
        "ik",
        gathered,
        tuple(primitives),
        env,
    )


def test_real_stabilizer_env_trains_saves_and_resumes_exactly(compose_inputs, tmp_path):  # noqa: F811
    """The stabilizer of GraspBall trains on the pair's preserved fingers, its residual stays
    in the unit box, and a paused run resumes to the same weights (the environment pickled)."""
    src = _source(compose_inputs)
    ppo = PPOParams(num_envs=2, num_steps_per_env=8, iterations=2, checkpoint_every=1)

    def make():
        return make_residual_env("stabilizer", src, 2)

    assert env_meta(make()) == {"finger_mask": "00101"}
    ref = train(make, ppo, 1, tmp_path / "a")
    train(make, ppo, 1, tmp_path / "b", until=1)
    resumed = train(make, ppo, 1, tmp_path / "b")
    assert resumed.resumed_from == 1 and resumed.rows == ref.rows
    assert all(torch.equal(ref.actor_state[k], resumed.actor_state[k]) for k in ref.actor_state)
    pol = TrainedResidual(ref.actor_state, NET, ref.obs_dim, ref.act_dim)
    fresh = make()
    assert ref.act_dim == len(fresh.pool.preserved) > 0  # the preserved joints of 00101 only
    obs = fresh.reset(3)
    u = pol.act(np.repeat(obs, 50, axis=0) * np.linspace(-20, 20, 100)[:, None])
    assert u.shape == (100, ref.act_dim) and np.abs(u).max() <= 1.0


def _stabilizer(obs_dim: int, act_dim: int, mask: str) -> TrainedResidual:
    """An untrained stabilizer whose output is far from 0 (its last layer's bias at 0.8)."""
    torch.manual_seed(0)
    net = {k: NET[k] for k in NETWORK_KEYS}
    state = _network(net, obs_dim, act_dim).state_dict()
    last = [k for k in state if k.endswith("bias")][-1]
    state[last] = torch.full_like(state[last], 0.8)
    return TrainedResidual(state, net, obs_dim, act_dim, {"finger_mask": mask})


def test_task_b_env_runs_the_given_stabilizer_not_q_hold(compose_inputs, tmp_path):  # noqa: F811
    from stages.primitives.policy import save_policy

    prim = tmp_path / "primitives" / "shard-00000"
    for skill, dim in (("GraspBall", 37), ("PushButton", 33)):
        save_policy(prim / "policies" / skill, skill, _random_policy(skill, dim).net, execute=2)
    src = _source(compose_inputs, [prim])
    probe = make_residual_env("stabilizer", src, 1)
    stab = _stabilizer(probe.obs_dim, probe.act_dim, "00101")
    with_stab = make_residual_env("task_b", src, 2, stabilizer=stab)
    hold = make_residual_env("task_b", src, 2)
    assert with_stab.stabilizer is stab and hold.stabilizer is None
    zero = np.zeros((2, with_stab.act_dim), dtype=np.float32)

    def rollout(env) -> np.ndarray:
        env.reset(5)
        for _ in range(3):
            env.step(zero)
        return np.stack([d.qpos.copy() for d in env.pool.datas])

    a, b = rollout(with_stab), rollout(hold)
    np.testing.assert_array_equal(rollout(hold), b)  # q_hold again: the same rollout
    assert not np.allclose(a, b)  # the stabilizer moved the hand
    # FullRes. runs none, and a stabilizer of other fingers is refused in one line
    with pytest.raises(ComposeInputError, match="no stabilizer alongside"):
        make_residual_env("fullres", src, 1, stabilizer=stab)
    full = make_residual_env(
        "fullres", src._replace(env=dataclasses.replace(src.env, beta_fingers_full=0.7)), 1
    )
    assert full.act_dim == 28 and full.bounds.fingers_full == 0.7  # its own bound, as configured
    # the Task-B view as configured: the masked residual's policy reads its own targets on the
    # preserved joints from the open pose on; FullRes. (Task B writes every joint) never
    cmd = src._replace(env=dataclasses.replace(src.env, task_b_view="commanded"))
    seen = make_residual_env("task_b", cmd, 1)
    assert seen.view.active and not hold.view.active
    assert not make_residual_env("fullres", cmd, 1).view.active
    seen.reset(5)
    pres = 6 + seen.pool.preserved
    first = seen.history[0][0]
    np.testing.assert_array_equal(first[pres], seen.pool.open_q[seen.pool.preserved])
    a_b = seen.a_b[0].copy()
    seen.step(np.zeros((1, seen.act_dim), dtype=np.float32))
    assert seen.t[0] == 1  # still in its episode: the last observation shows the executed targets
    np.testing.assert_array_equal(
        seen.history[0][-1][pres], np.clip(a_b[pres], seen.pool.lo[pres], seen.pool.hi[pres])
    )
    other = _stabilizer(probe.obs_dim, probe.act_dim, "00111")
    with pytest.raises(ComposeInputError, match="trained on finger mask 00111") as e:
        make_residual_env("task_b", src, 1, stabilizer=other)
    assert "\n" not in str(e.value)


def test_task_b_distance_term_is_the_slip_of_the_step(compose_inputs, tmp_path):  # noqa: F811
    """The Task-B distance penalty is potential-based: each step pays w_dist times the increase
    of the capped displacement, so an episode's terms sum to the slip from the hand-over and
    holding at any displacement costs nothing more (no reason to drop sooner)."""
    from stages.compose.terms import TaskBWeights, task_b_reward
    from stages.compose.vec_env import RETAIN_TRANSLATION as CAP
    from stages.primitives.policy import save_policy

    w, u = TaskBWeights(), np.zeros(3)
    path = [0.004, 0.01, 0.03, 0.03, 0.03, 0.02, 0.049, 0.3]  # slips, holds, wins back, drops
    prev, total = 0.002, 0.0
    for d in path:
        total += task_b_reward(w, 0.0, False, d, u, d >= CAP, prev, CAP)["dist"]
        prev = d
    assert total == pytest.approx(-w.w_dist * (CAP - 0.002))  # the drop's slip capped at 5 cm
    assert task_b_reward(w, 0.0, False, 0.03, u, False, 0.03, CAP)["dist"] == 0.0
    assert task_b_reward(w, 0.0, False, 0.02, u, False, 0.03, CAP)["dist"] == pytest.approx(0.1)
    # in the environment: measured from the hand-over, and a drop pays its slip to the cap
    prim = tmp_path / "primitives" / "shard-00000"
    for skill, dim in (("GraspBall", 37), ("PushButton", 33)):
        save_policy(prim / "policies" / skill, skill, _random_policy(skill, dim).net, execute=2)
    env = make_residual_env("task_b", _source(compose_inputs, [prim]), 2)
    env.reset(5)
    start = [env.pool.displacement(i) for i in range(2)]
    np.testing.assert_array_equal(env.disp, start)
    env.pool.held_pos[1] = env.pool.held_pos[1] + 1.0  # env 1 now reads as dropped
    res = env.step(np.zeros((2, env.act_dim), dtype=np.float32))
    assert res.terminated.tolist() == [False, True]
    d0 = env.pool.displacement(0)
    assert res.info["reward/dist"][0] == pytest.approx(-w.w_dist * (d0 - start[0]))
    assert res.info["reward/dist"][1] == pytest.approx(-w.w_dist * (CAP - start[1]))
    assert res.info["reward/drop"].tolist() == [0.0, -w.w_drop]
    assert env.disp[0] == pytest.approx(d0)
