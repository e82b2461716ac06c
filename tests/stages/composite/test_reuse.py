"""The Task-A phase run once and restored for every row: the same records as the runtime."""

from __future__ import annotations

import json
import os
from pathlib import Path

import mujoco
import numpy as np
import pytest

from stages.compose.runtime import run_composite
from stages.composite.reuse import STATE_SPEC, TaskAStart, run_rows, task_a_phase
from stages.held.states import restore_state
from stages.primitives.config import PrimitivesConfig, SkillEnvParams
from stages.primitives.reader import SkillItem, make_env
from tests.stages.compose.cenv_fixtures import compose_inputs, world  # noqa: F401
from tests.stages.compose.test_runtime import _random_policy

pytestmark = pytest.mark.slow


def _plain(records):
    """Records comparable with == (NaN, the displacement before init, as a string)."""
    return [json.dumps(r, sort_keys=True, default=str) for r in records]


@pytest.fixture(scope="module")
def pair(world):  # noqa: F811
    return world._replace(
        policy_a=_random_policy("GraspBall", 37), policy_b=_random_policy("PushButton", 33)
    )


def test_init_failures_match_the_runtime(pair):
    cfg = PrimitivesConfig(env=SkillEnvParams(max_steps=6))
    starts = task_a_phase(pair, [4, 0, 2], 3, cfg, num_envs=2)
    assert [s.g for s in starts] == [4, 0, 2] and not any(s.init_ok for s in starts)
    for row in ("Frozen", "Decomp."):
        mine = run_rows(pair, row, starts, 3, cfg)
        assert _plain(mine) == _plain(run_composite(pair, row, [4, 0, 2], 3, cfg))


def _held_starts(pair, cfg, n):
    """Task-A phases that ended held: the library's held states in the skill scene."""
    item = SkillItem(pair.task_a, pair.scene_cfg, pair.object_dir, pair.library.reference)
    env = make_env(cfg, item)
    lib = pair.library
    out = []
    for g in range(n):
        k = g % lib.size
        restore_state(env.scene.model, env.data, lib.state[k], lib.fingerprint)
        state = np.empty(mujoco.mj_stateSize(env.scene.model, STATE_SPEC))
        mujoco.mj_getState(env.scene.model, env.data, state, STATE_SPEC)
        out.append(TaskAStart(g, True, 7, state, lib.reference[k].copy(), 11 + g, 5 + g))
    return out


def test_rows_from_held_states_do_not_depend_on_batching(pair):
    cfg = PrimitivesConfig()
    starts = _held_starts(pair, cfg, 3)
    one = run_rows(pair, "Decomp.", starts, 3, cfg, num_envs=1, task_b_max_steps=8)
    three = run_rows(pair, "Decomp.", starts, 3, cfg, num_envs=3, task_b_max_steps=8)
    assert _plain(one) == _plain(three)
    assert all(r["init_ok"] and r["task_a_steps"] == 7 for r in one)
    assert any(r["task_b_steps"] > 0 for r in one)  # the held states reach Task B


def test_a_stored_state_steps_exactly_like_the_original(pair):
    cfg = PrimitivesConfig()
    item = SkillItem(pair.task_a, pair.scene_cfg, pair.object_dir, pair.library.reference)
    a, b = make_env(cfg, item), make_env(cfg, item)
    a.reset(np.random.default_rng(0))
    rng = np.random.default_rng(1)
    for _ in range(3):
        a.step(a.lo + (a.hi - a.lo) * rng.random(a.lo.shape))
    state = np.empty(mujoco.mj_stateSize(a.scene.model, STATE_SPEC))
    mujoco.mj_getState(a.scene.model, a.data, state, STATE_SPEC)
    b.reset(np.random.default_rng(5))
    mujoco.mj_setState(b.scene.model, b.data, state, STATE_SPEC)
    act = a.lo + (a.hi - a.lo) * rng.random(a.lo.shape)
    a.step(act)
    b.step(act)
    assert np.array_equal(a.data.qpos, b.data.qpos) and np.array_equal(a.data.qvel, b.data.qvel)


@pytest.mark.skipif(
    not os.environ.get("DEXFORGE_COMPOSITE_DATA"),
    reason="needs a data tree with compose and its upstream artifacts (DEXFORGE_COMPOSITE_DATA)",
)
def test_every_row_matches_the_runtime_on_trained_artifacts():
    """On a real tree (e.g. a default-profile run's data/): held Task-A phases, every row with
    its residuals, the records equal run_composite's at num_envs=1 (whose residual calls are
    batch-1, as RowWise's)."""
    from pipeline.registry import UpstreamView, get_stage, load_stage_package
    from pipeline.schema import build_config
    from stages.compose.reader import load_task_b_residual
    from stages.composite.rollouts import _world, upstream_inputs
    from stages.stabilize.reader import load_stabilizer

    load_stage_package()
    data = Path(os.environ["DEXFORGE_COMPOSITE_DATA"])
    upstream = {}
    for name in get_stage("composite").inputs:
        dirs = tuple(sorted((data / name).glob("shard-*")))
        params = json.loads((dirs[0] / "manifest.json").read_text())["params"][name]
        cfg = build_config(get_stage(name).config, params, name)
        gathered = data / name / "gathered"
        upstream[name] = UpstreamView(name, dirs, (), cfg, gathered if gathered.is_dir() else None)
    real = _world(upstream_inputs(upstream), "GraspBall", "PushButton")
    pcfg = upstream["primitives"].config
    dirs = upstream["compose"].shard_dirs
    stab = load_stabilizer(upstream["stabilize"].shard_dirs, "GraspBall")
    res = load_task_b_residual(dirs, "GraspBall", "PushButton")
    starts = task_a_phase(real, [0, 1], 99, pcfg)
    assert any(s.init_ok for s in starts)
    for row in ("Frozen", "Decomp.", "Ours", "-Trans."):
        kw = {"stabilizer": stab, "b_residual": res} if row in ("Ours", "-Trans.") else {}
        mine = run_rows(real, row, starts, 99, pcfg, **kw)
        ref = run_composite(real, row, [0, 1], 99, pcfg, num_envs=1, **kw)
        assert _plain(mine) == _plain(ref), row
