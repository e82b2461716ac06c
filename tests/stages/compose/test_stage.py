"""The compose stage's items, per-item outputs, cache and resume (on the tiny TargetEnv in
place of the composite environments, which tests/stages/compose/test_residual_envs.py and
friends cover; the real chain runs in the default-profile `dvc repro`)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import stages.compose.stage as stage_mod
from pipeline.config import build_config
from pipeline.registry import ItemContext, ShardContext, item_seed
from stages.compose.config import ComposeConfig, ComposeConfigError
from stages.compose.envs import union_mask
from stages.compose.ppo_log import CURVES_FILE, TB_FILE, read_curves
from stages.compose.reader import load_task_b_residual, residual_dirs, residual_summary
from stages.compose.stage import Compose
from tests.stages.compose.cenv_fixtures import compose_inputs  # noqa: F401
from tests.stages.compose.tiny_env import Interrupted, KilledEnv, TargetEnv

TINY_PPO = {"num_envs": 8, "num_steps_per_env": 8, "iterations": 4, "checkpoint_every": 2}
TINY = {
    "task_a": ["GraspBall", "PickCan"],
    "task_b": ["OpenDoor", "PushButton"],
    "stabilizer": TINY_PPO,
    "task_b_ppo": TINY_PPO,
    "fullres": TINY_PPO,
    "num_shards": 10,
}


def _cfg(**kw) -> ComposeConfig:
    return build_config(ComposeConfig, {**TINY, **kw}, "compose", ComposeConfigError)


@pytest.fixture
def tiny_envs(monkeypatch):
    """The stage's environments replaced by TargetEnv (its source: the item's names)."""
    made = []

    def source(kind, a, b, task_bs, upstream, env):
        return (kind, a, b)

    def make(kind, src, num_envs):
        made.append(src)
        return TargetEnv(num_envs)

    monkeypatch.setattr(stage_mod, "env_source", source)
    monkeypatch.setattr(stage_mod, "make_residual_env", make)
    return made


def _ctx(cfg, index, out, cache):
    return ItemContext(
        "compose", cfg, index, item_seed(cfg.seed, index), out, {}, cache, stage_code="code"
    )


def test_plan_stabilizers_then_pairs_task_a_major(tiny_envs):
    items = Compose().plan(_cfg(), {}, Path("."))
    assert [i.name for i in items] == [
        "stabilizer__GraspBall",
        "stabilizer__PickCan",
        "task_b__GraspBall__OpenDoor",
        "task_b__GraspBall__PushButton",
        "task_b__PickCan__OpenDoor",
        "task_b__PickCan__PushButton",
        "fullres__GraspBall__OpenDoor",
        "fullres__GraspBall__PushButton",
        "fullres__PickCan__OpenDoor",
        "fullres__PickCan__PushButton",
    ]
    only = Compose().plan(_cfg(kinds=["fullres"]), {}, Path("."))
    assert [i.kind for i in only] == ["fullres"] * 4


def test_config_rejects_unknown_skills_and_kinds():
    with pytest.raises(ComposeConfigError, match="unknown skill 'OpenDoor'"):
        _cfg(task_a=["OpenDoor"])
    with pytest.raises(ComposeConfigError, match="compose.kinds"):
        _cfg(kinds=["bogus"])
    with pytest.raises(ComposeConfigError, match="compose.task_b_ppo.num_mini_batches"):
        _cfg(task_b_ppo={**TINY_PPO, "num_envs": 3, "num_steps_per_env": 3})


def test_union_mask():
    assert union_mask(["00101", "00111", "00101"]) == "00111"


def test_item_outputs_reader_and_cache(tiny_envs, tmp_path):
    cfg = _cfg()
    stage = Compose()
    items = stage.plan(cfg, {}, Path("."))
    k = 2  # task_b__GraspBall__OpenDoor
    shard = tmp_path / "shard"
    res = stage.process(items[k], _ctx(cfg, k, shard, tmp_path / "cache"))
    d = shard / "residuals" / "task_b__GraspBall__OpenDoor"
    assert sorted(p.relative_to(d).as_posix() for p in d.rglob("*") if p.is_file()) == sorted(
        ["residual.pt", "residual.json", CURVES_FILE, TB_FILE, "summary.json"]
    )
    assert len(read_curves(d / CURVES_FILE)) == 4
    summary = residual_summary([shard], "task_b__GraspBall__OpenDoor")
    assert summary == res.record and summary["env_steps"] == 4 * 64
    assert summary["final_return"] is not None
    pol = load_task_b_residual([shard], "GraspBall", "OpenDoor")
    assert (pol.obs_dim, pol.act_dim) == (3, 2)
    assert pol.meta["kind"] == "task_b" and pol.meta["env"] == cfg.env.__dict__
    assert list(residual_dirs([shard])) == ["task_b__GraspBall__OpenDoor"]
    assert not (tmp_path / "cache" / "runs").exists() or not any(
        (tmp_path / "cache" / "runs").iterdir()
    )  # the run's checkpoints are gone once its result is cached
    # the same item in a fresh cache: the same bytes
    again = tmp_path / "again"
    stage.process(items[k], _ctx(cfg, k, again, tmp_path / "cache2"))
    for f in d.rglob("*"):
        if f.is_file():
            assert (again / f.relative_to(shard)).read_bytes() == f.read_bytes(), f
    # with the first cache: restored, not retrained
    n = len(tiny_envs)
    third = tmp_path / "third"
    rec = stage.process(items[k], _ctx(cfg, k, third, tmp_path / "cache"))
    assert len(tiny_envs) == n and rec.payload["timings"] == {}
    assert (third / d.relative_to(shard) / "residual.pt").read_bytes() == (
        d / "residual.pt"
    ).read_bytes()
    out = stage.write_shard([res], ShardContext("compose", cfg, 0, 1, (k, k + 1), shard, {}))
    assert out.counts == {"residuals": 1}
    assert stage.metrics([out.summary])["task_b__GraspBall__OpenDoor"]["env_steps"] == 256


def test_killed_item_resumes_from_its_checkpoint(tiny_envs, monkeypatch, tmp_path):
    cfg = _cfg()
    stage = Compose()
    items = stage.plan(cfg, {}, Path("."))
    ref = tmp_path / "ref"
    stage.process(items[0], _ctx(cfg, 0, ref, tmp_path / "c0"))
    kill = {"at": 8 * 3 + 5}  # in iteration 4 of 4 (8 envs x 8 steps): after the it-2 checkpoint

    def make(kind, src, num_envs):
        return KilledEnv(kill["at"], num_envs=num_envs)

    monkeypatch.setattr(stage_mod, "make_residual_env", make)
    out = tmp_path / "run"
    with pytest.raises(Interrupted):
        stage.process(items[0], _ctx(cfg, 0, out, tmp_path / "c1"))
    kill["at"] = 10**9
    rec = stage.process(items[0], _ctx(cfg, 0, out, tmp_path / "c1"))
    assert rec.payload["timings"]["resumed_from"] == 2
    name = "residuals/stabilizer__GraspBall"
    for f in ("residual.pt", CURVES_FILE, TB_FILE, "summary.json"):
        assert (out / name / f).read_bytes() == (ref / name / f).read_bytes(), f
    assert json.loads((out / name / "summary.json").read_text())["iterations"] == 4


def test_plan_nofinger_kinds_follow_in_kinds_order(tiny_envs):
    cfg = _cfg(kinds=["task_b_nofinger", "stabilizer_nofinger"], task_a=["PickCan"])
    items = Compose().plan(cfg, {}, Path("."))
    assert [i.name for i in items] == [
        "stabilizer_nofinger__PickCan",
        "task_b_nofinger__PickCan__OpenDoor",
        "task_b_nofinger__PickCan__PushButton",
    ]
    assert cfg.ppo("task_b_nofinger") is cfg.task_b_ppo


def test_changed_env_settings_train_anew_not_from_the_cache(tiny_envs, tmp_path):
    stage, cache = Compose(), tmp_path / "cache"
    cfg = _cfg()
    item = stage.plan(cfg, {}, Path("."))[0]
    stage.process(item, _ctx(cfg, 0, tmp_path / "a", cache))
    n = len(tiny_envs)
    stage.process(item, _ctx(cfg, 0, tmp_path / "b", cache))
    assert len(tiny_envs) == n  # the same settings: restored
    other = _cfg(env={"beta": 0.1})
    rec = stage.process(item, _ctx(other, 0, tmp_path / "c", cache))
    assert len(tiny_envs) == n + 1 and rec.payload["timings"]
    meta = json.loads((tmp_path / "c/residuals/stabilizer__GraspBall/residual.json").read_text())
    assert meta["meta"]["env"]["beta"] == 0.1


@pytest.mark.slow
def test_real_stabilizer_env_trains_saves_and_resumes_exactly(compose_inputs, tmp_path):  # noqa: F811
    """The stage's env bridge on a real held-state library and mask (cenv's fixtures): the
    stabilizer of GraspBall trains on the pair's preserved fingers, its residual stays in the
    unit box, and a paused run resumes to the same weights (the environment pickled)."""
    import numpy as np
    import torch

    from stages.compose.config import EnvParams
    from stages.compose.envs import EnvSource, env_meta, make_residual_env
    from stages.compose.ppo import PPOParams, train
    from stages.compose.residual import TrainedResidual

    scene_cfg, objects, shard, gathered = compose_inputs
    env = EnvParams(stabilizer_episode_steps=12, transition_steps=4)
    src = EnvSource(
        "GraspBall",
        "PushButton",
        ("PushButton",),
        scene_cfg,
        objects,
        (shard,),
        "ik",
        gathered,
        (),
        env,
    )
    ppo = PPOParams(num_envs=2, num_steps_per_env=8, iterations=2, checkpoint_every=1)

    def make():
        return make_residual_env("stabilizer", src, 2)

    assert env_meta(make()) == {"finger_mask": "00101"}
    ref = train(make, ppo, 1, tmp_path / "a")
    train(make, ppo, 1, tmp_path / "b", until=1)
    resumed = train(make, ppo, 1, tmp_path / "b")
    assert resumed.resumed_from == 1 and resumed.rows == ref.rows
    assert all(torch.equal(ref.actor_state[k], resumed.actor_state[k]) for k in ref.actor_state)
    net = {"hidden_dims": [64, 64], "activation": "elu", "obs_normalization": True, "init_std": 0.5}
    pol = TrainedResidual(ref.actor_state, net, ref.obs_dim, ref.act_dim)
    fresh = make()
    assert ref.act_dim == len(fresh.pool.preserved) > 0  # the preserved joints of 00101 only
    obs = fresh.reset(3)
    u = pol.act(np.repeat(obs, 50, axis=0) * np.linspace(-20, 20, 100)[:, None])
    assert u.shape == (100, ref.act_dim) and np.abs(u).max() <= 1.0
