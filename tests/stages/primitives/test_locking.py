"""Locked fingers in Task-B episodes: which subsets an expert allows, the drawn targets, the
environment holding them whatever the action, the expert's pull with a two-finger hook, and the
stage's streams (other skills untouched)."""

import itertools

import numpy as np
import pytest

from pipeline.config import build_config
from pipeline.errors import ConfigError
from stages.primitives.build import LOCKED, SkillItem, build_skill, demo_locks, eval_locks, make_env
from stages.primitives.config import PrimitivesConfig
from stages.primitives.demos import expert_episode
from stages.primitives.locking import FingerLock, draw_lock, lockable_sets
from stages.primitives.registry import env_factory
from stages.primitives.task_b_experts import ButtonExpert, HookExpert


@pytest.fixture(scope="module")
def microwave():
    return env_factory("OpenMicrowave")(None)


def _ranges(env):
    s = env.scene
    upper = s.model.jnt_range[s.model.dof_jntid[s.finger_dof_adr], 1]
    return s.hand.pose_vector("open"), upper


def test_lockable_sets_follow_each_experts_rule(microwave):
    hand = microwave.scene.hand
    names = [f.name for f in hand.fingers]
    assert names == ["ff", "mf", "rf", "lf", "th"]
    every = [set(s) for r in range(1, 6) for s in itertools.combinations(names, r)]
    hook = [set(s) for s in lockable_sets(hand, HookExpert)]
    # two of the three hook fingers stay free: any of {lf, th} plus at most one of ff, mf, rf
    assert hook == [s for s in every if len({"ff", "mf", "rf"} - s) >= 2]
    assert len(hook) == 4 * 4 - 1 and {"rf", "lf", "th"} in hook and {"ff", "mf"} not in hook
    press = [set(s) for s in lockable_sets(hand, ButtonExpert)]
    assert len(press) == 2**4 - 1 and all("ff" not in s for s in press)


def test_drawn_targets_lie_between_open_and_the_curl_and_are_reproducible(microwave):
    hand = microwave.scene.hand
    open_q, upper = _ranges(microwave)
    seen = set()
    for k in range(40):
        a = draw_lock(np.random.default_rng(k), hand, HookExpert, open_q, upper, 0.5)
        b = draw_lock(np.random.default_rng(k), hand, HookExpert, open_q, upper, 0.5)
        assert a.fingers == b.fingers and np.array_equal(a.q, b.q)
        lo, hi = open_q[a.index], open_q[a.index] + 0.5 * (upper[a.index] - open_q[a.index])
        assert np.all(a.q >= np.minimum(lo, hi) - 1e-12) and np.all(a.q <= np.maximum(lo, hi))
        joints = [j for f in hand.fingers if f.name in a.fingers for j in f.joints]
        assert [hand.finger_joints[i] for i in a.index] == joints
        seen.add(a.fingers)
    assert len(seen) > 5  # the subsets vary


def _lock(env, fingers, frac=0.8):
    hand = env.scene.hand
    open_q, upper = _ranges(env)
    idx = [i for i, j in enumerate(hand.finger_joints) if j[:2].lower() in fingers]
    idx = np.array(idx)
    return FingerLock(tuple(fingers), idx, open_q[idx] + frac * (upper[idx] - open_q[idx]))


def test_env_starts_and_keeps_locked_fingers_whatever_the_action(microwave):
    env = microwave
    lock = _lock(env, ("rf", "lf", "th"), 0.6)
    env.locked = lock
    try:
        env.reset(np.random.default_rng(0))
        qadr = env.scene.finger_qpos_adr
        np.testing.assert_allclose(env.data.qpos[qadr[lock.index]], lock.q)
        action = np.concatenate([env.data.qpos[env.scene.wrist_qpos_adr], np.zeros(22)])
        free = np.setdiff1d(np.arange(22), lock.index)
        action[6 + free[:4]] = 0.5  # the index finger's joints: commanded to flex
        for _ in range(25):
            obs = env.step(action)
        q = env.data.qpos[qadr]
        want = action.copy()
        want[6 + lock.index] = lock.q  # what the env writes: the locked targets
        np.testing.assert_allclose(
            env.data.ctrl[env.scene.actuator_ids], env.scene.action_ctrl(want)
        )
        # curled fingers press on each other, so they sit near their targets, far from the
        # action's open 0
        assert np.abs(q[lock.index] - lock.q).max() < 0.25 < np.abs(lock.q).max()
        assert np.abs(q[free[1:4]] - 0.5).max() < 0.05  # the free joints follow the action
        np.testing.assert_allclose(obs[6:28], q)  # the policy reads the measured joints
    finally:
        env.locked = None
    env.reset(np.random.default_rng(0))
    np.testing.assert_allclose(
        env.data.qpos[qadr[lock.index]], env.scene.hand.pose_vector("open")[lock.index], atol=1e-9
    )


@pytest.mark.slow
def test_the_hook_expert_opens_the_microwave_with_rf_lf_and_th_locked(microwave):
    env = microwave
    env.locked = _lock(env, ("rf", "lf", "th"))
    expert = HookExpert()
    try:
        ep = expert_episode(env, expert, np.random.default_rng(3))
        assert ep.success, ep.failure_reason
        # the labels on the locked joints are the locked targets, every step
        np.testing.assert_allclose(
            ep.labels[:, 6 + env.locked.index],
            np.broadcast_to(env.locked.q, (ep.steps, len(env.locked.q))),
        )
    finally:
        env.locked = None


def test_lock_skills_must_be_task_b_skills():
    with pytest.raises(ConfigError, match="primitives.lock.skills: 'GraspBall' is not a Task-B"):
        build_config(PrimitivesConfig, {"lock": {"skills": ["GraspBall"]}}, "primitives")
    with pytest.raises(ConfigError, match="'OpenOven' is not a Task-B skill; valid: OpenDoor"):
        build_config(PrimitivesConfig, {"lock": {"skills": ["OpenOven"]}}, "primitives")
    # a listed skill the stage does not build is no error (it only applies where built)
    cfg = build_config(PrimitivesConfig, {"skills": ["GraspBall"]}, "primitives")
    assert cfg.lock.skills == ("OpenMicrowave",)


def test_locks_are_drawn_only_for_listed_skills_and_on_their_own_streams(microwave):
    cfg = build_config(
        PrimitivesConfig,
        {"demos": 200, "eval_episodes": 6, "lock": {"skills": ["OpenMicrowave"], "fraction": 0.5}},
        "primitives",
    )
    expert = HookExpert()
    locks = demo_locks(cfg, microwave, expert, "OpenMicrowave")
    n = sum(lock is not None for lock in locks)
    assert 70 <= n <= 130  # ~ fraction 0.5 of 200
    assert demo_locks(cfg, microwave, expert, "OpenDoor") == [None] * 200
    assert eval_locks(cfg, microwave, expert, "OpenDoor") == []
    ev = eval_locks(cfg, microwave, expert, "OpenMicrowave")
    assert len(ev) == 6 and all(isinstance(x, FingerLock) for x in ev)
    # the training seed draws the demonstrations' locks, the evaluation seed the evaluation's
    other = build_config(
        PrimitivesConfig,
        {"demos": 200, "eval_episodes": 6, "train_seed": 7, "lock": {"skills": ["OpenMicrowave"]}},
        "primitives",
    )
    ev2 = eval_locks(other, microwave, expert, "OpenMicrowave")
    assert all(np.array_equal(a.q, b.q) for a, b in zip(ev, ev2, strict=True))
    assert [x is None for x in demo_locks(other, microwave, expert, "OpenMicrowave")] != [
        x is None for x in locks
    ]


@pytest.mark.slow
def test_a_listed_skill_is_evaluated_on_locked_episodes_and_others_are_unchanged(tmp_path):
    tiny = dict(
        skills=("PushButton",),
        demos=3,
        eval_episodes=2,
        mcap_samples=1,
        policy={"steps": 10, "batch_size": 16, "width": 32, "depth": 1},
        num_shards=1,
    )
    item = SkillItem("PushButton", None, "")
    plain = build_config(PrimitivesConfig, tiny, "primitives")
    locked = build_config(
        PrimitivesConfig,
        {**tiny, "lock": {"skills": ["PushButton"], "fraction": 1.0}},
        "primitives",
    )
    a = build_skill(plain, item, tmp_path / "a")
    b = build_skill(locked, item, tmp_path / "b")
    assert [r["controller"] for r in a["rows"]] == ["expert"] * 2 + ["policy"] * 2
    ctrl = [r["controller"] for r in b["rows"]]
    assert (
        ctrl == ["expert"] * 2 + ["expert" + LOCKED] * 2 + ["policy"] * 2 + ["policy" + LOCKED] * 2
    )
    assert all(r["locked"] == "" for r in b["rows"] if not r["controller"].endswith(LOCKED))
    assert all(
        "ff" not in r["locked"] and r["locked"]
        for r in b["rows"]
        if r["controller"].endswith(LOCKED)
    )
    assert all(lock is not None for lock in b["demo_locks"]) and a["demo_locks"] == [None] * 3
    # every demonstration locked: its locked joints never move from their targets' labels
    for lock, demo in zip(b["demo_locks"], b["demos"], strict=True):
        assert np.allclose(demo.labels[:, 6 + lock.index], lock.q)
    # the plain evaluation episodes are the same episodes for the expert (the same streams)
    assert [r for r in a["rows"] if r["controller"] == "expert"] == [
        r for r in b["rows"] if r["controller"] == "expert"
    ]
    assert "PushButton_policy_locked_0000.mcap" in {p.split("/")[-1] for p in b["mcap"]}
    # a skill not listed builds byte for byte as without the setting
    env = make_env(plain, item)
    assert demo_locks(locked, env, None, "OpenDoor") == [None] * 3
