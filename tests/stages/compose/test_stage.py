"""The compose stage's items, per-item outputs, cache and resume (on the tiny TargetEnv in
place of the composite environments, which tests/stages/compose/test_envs.py and friends
cover; the real chain runs in the default-profile `dvc repro`), and the stabilize stage's
stabilizer each Task-B item trains with."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import stages.compose.stage as stage_mod
from pipeline.config import build_config
from pipeline.registry import ItemContext, ShardContext, UpstreamView, item_seed
from stages.compose.config import (
    ComposeConfig,
    ComposeConfigError,
    StabilizeConfig,
    StabilizerEnvParams,
)
from stages.compose.envs import EnvSource, union_mask
from stages.compose.ppo import PPOParams, train
from stages.compose.ppo_log import CURVES_FILE, TB_FILE, read_curves
from stages.compose.reader import load_task_b_residual, residual_dirs, residual_summary
from stages.compose.residual import save_residual
from stages.compose.stage import Compose
from stages.stabilize.reader import StabilizeArtifactError, load_stabilizer
from tests.stages.compose.tiny_env import Interrupted, KilledEnv, TargetEnv

TINY_PPO = {"num_envs": 8, "num_steps_per_env": 8, "iterations": 4, "checkpoint_every": 2}
TINY = {
    "task_a": ["GraspBall", "PickCan"],
    "task_b": ["OpenDoor", "PushButton"],
    "task_b_ppo": TINY_PPO,
    "fullres": TINY_PPO,
    "num_shards": 8,
}
STABILIZERS = ("stabilizer__GraspBall", "stabilizer__PickCan", "stabilizer_nofinger__PickCan")


def _cfg(**kw) -> ComposeConfig:
    return build_config(ComposeConfig, {**TINY, **kw}, "compose", ComposeConfigError)


def stabilize_view(root: Path, names=STABILIZERS, artifact_id="stab-1", **env) -> UpstreamView:
    """A stabilize artifact of TargetEnv-sized stabilizers (obs 3, act 2; each its own weights)."""
    params = PPOParams(num_envs=4, num_steps_per_env=4, iterations=1, checkpoint_every=1)
    shard = root / "stabilize" / "shard-00000"
    for k, name in enumerate(names):
        run = train(lambda: TargetEnv(4), params, k, root / "stab-runs" / name)
        save_residual(shard / "residuals" / name, run.actor_state, params, 3, 2, {"name": name})
    cfg = StabilizeConfig(env=StabilizerEnvParams(**env))
    return UpstreamView("stabilize", (shard,), ({"artifact_id": artifact_id},), cfg)


@pytest.fixture(scope="module")
def upstream(tmp_path_factory):
    return {"stabilize": stabilize_view(tmp_path_factory.mktemp("up"))}


@pytest.fixture
def tiny_envs(monkeypatch):
    """The stage's environments replaced by TargetEnv; each build is recorded as (source,
    the stabilizer given)."""
    made = []

    def source(kind, a, b, task_bs, upstream, env):
        return EnvSource(a, b, (), None, {}, (), "ik", Path("."), (), env)

    def make(kind, src, num_envs, stabilizer=None):
        made.append((src, stabilizer))
        return TargetEnv(num_envs)

    monkeypatch.setattr(stage_mod, "env_source", source)
    monkeypatch.setattr(stage_mod, "make_residual_env", make)
    return made


def _ctx(cfg, index, out, cache, upstream):
    return ItemContext(
        "compose", cfg, index, item_seed(cfg.seed, index), out, upstream, cache, stage_code="code"
    )


def _meta(shard: Path, name: str) -> dict:
    return json.loads((shard / "residuals" / name / "residual.json").read_text())


def test_plan_pairs_task_a_major_with_their_stabilizers(tiny_envs, upstream):
    items = Compose().plan(_cfg(), upstream, Path("."))
    assert [i.name for i in items] == [
        "task_b__GraspBall__OpenDoor",
        "task_b__GraspBall__PushButton",
        "task_b__PickCan__OpenDoor",
        "task_b__PickCan__PushButton",
        "fullres__GraspBall__OpenDoor",
        "fullres__GraspBall__PushButton",
        "fullres__PickCan__OpenDoor",
        "fullres__PickCan__PushButton",
    ]
    alongside = [i.stabilizer.name if i.stabilizer else None for i in items]
    assert alongside == ["stabilizer__GraspBall"] * 2 + ["stabilizer__PickCan"] * 2 + [None] * 4
    only = Compose().plan(_cfg(kinds=["fullres"]), upstream, Path("."))
    assert [i.kind for i in only] == ["fullres"] * 4
    hold = Compose().plan(_cfg(task_b_stabilizer="hold"), upstream, Path("."))
    assert [i.name for i in hold] == [i.name for i in items]
    assert all(i.stabilizer is None for i in hold)
    # the environments: the stabilizer's bound from stabilize.env, the rest from compose.env
    env = items[0].source.env
    assert (env.beta, env.beta_fingers, env.transition_steps) == (0.15, 0.2, 10)
    assert env.beta_fingers_full == 1.0  # FullRes.'s own finger bound
    nofinger = Compose().plan(
        _cfg(kinds=["task_b_nofinger", "fullres"], task_a=["PickCan"]), upstream, Path(".")
    )
    assert [(i.name, i.stabilizer and i.stabilizer.name) for i in nofinger] == [
        ("fullres__PickCan__OpenDoor", None),
        ("fullres__PickCan__PushButton", None),
        ("task_b_nofinger__PickCan__OpenDoor", "stabilizer_nofinger__PickCan"),
        ("task_b_nofinger__PickCan__PushButton", "stabilizer_nofinger__PickCan"),
    ]  # KINDS order, whatever the listing's
    cfg = _cfg()
    assert cfg.ppo("task_b_nofinger") is cfg.task_b_ppo


def test_plan_refuses_a_missing_stabilizer_and_a_second_transition(tiny_envs, upstream, tmp_path):
    with pytest.raises(StabilizeArtifactError) as e:
        Compose().plan(_cfg(task_a=["PourMug"]), upstream, Path("."))
    msg = str(e.value)
    assert "no stabilizer 'stabilizer__PourMug'" in msg and "stabilizer__GraspBall" in msg
    assert "\n" not in msg
    with pytest.raises(StabilizeArtifactError, match="'stabilizer_nofinger__GraspBall'"):
        Compose().plan(_cfg(kinds=["task_b_nofinger"]), upstream, Path("."))
    # FullRes. and q_hold run no stabilizer: none is needed
    assert Compose().plan(_cfg(task_a=["PourMug"], kinds=["fullres"]), upstream, Path("."))
    assert Compose().plan(_cfg(task_a=["PourMug"], task_b_stabilizer="hold"), upstream, Path("."))
    other = {"stabilize": stabilize_view(tmp_path, names=(), transition_steps=5)}
    with pytest.raises(ComposeConfigError, match="stabilize.env.transition_steps=5") as e:
        Compose().plan(_cfg(), other, Path("."))
    assert "\n" not in str(e.value)


def test_config_rejects_unknown_skills_and_kinds():
    with pytest.raises(ComposeConfigError, match="unknown skill 'OpenDoor'"):
        _cfg(task_a=["OpenDoor"])
    with pytest.raises(ComposeConfigError, match="compose.kinds"):
        _cfg(kinds=["bogus"])
    with pytest.raises(ComposeConfigError, match="compose.kinds"):
        _cfg(kinds=["stabilizer"])  # the stabilize stage's
    with pytest.raises(ComposeConfigError, match="compose.task_b_stabilizer"):
        _cfg(task_b_stabilizer="jointly")
    with pytest.raises(ComposeConfigError, match="compose.task_b_ppo.num_mini_batches"):
        _cfg(task_b_ppo={**TINY_PPO, "num_envs": 3, "num_steps_per_env": 3})


def test_budget_scale_trains_every_kind_of_a_pair_longer(tiny_envs, upstream, tmp_path):
    """compose.budget_scale multiplies the iterations of every residual kind on that Task B's
    pairs (the rows get the same budget), not the other pairs'; the schedule's costs follow."""
    cfg, stage = _cfg(budget_scale={"PushButton": 3}), Compose()
    items = stage.plan(cfg, upstream, Path("."))
    iters = {i.name: cfg.ppo(i.kind, i.task_b).iterations for i in items}
    assert iters == {i.name: 4 * (3 if i.task_b == "PushButton" else 1) for i in items} and {
        i.kind for i in items if i.task_b == "PushButton"
    } == {"task_b", "fullres"}
    costs = {i.name: stage.item_cost(i, cfg) for i in items}
    assert costs["fullres__PickCan__PushButton"] == 3 * costs["fullres__PickCan__OpenDoor"] == 768
    assert cfg.ppo("task_b_nofinger", "PushButton").iterations == 12
    assert cfg.ppo("task_b") is cfg.task_b_ppo
    assert _cfg().ppo("task_b", "PushButton").iterations == 4
    # the item trains its scaled budget: 12 iterations, recorded in its curves and summary
    k = next(n for n, i in enumerate(items) if i.name == "task_b__GraspBall__PushButton")
    shard = tmp_path / "shard"
    res = stage.process(items[k], _ctx(cfg, k, shard, tmp_path / "cache", upstream))
    d = shard / "residuals" / "task_b__GraspBall__PushButton"
    assert len(read_curves(d / CURVES_FILE)) == 12 and res.record["env_steps"] == 12 * 64
    assert residual_summary([shard], "task_b__GraspBall__PushButton")["iterations"] == 12
    with pytest.raises(ComposeConfigError, match=r"unknown Task-B skills \['PickCan'\]"):
        _cfg(budget_scale={"PickCan": 2})
    with pytest.raises(ComposeConfigError, match="budget_scale.OpenDoor: 0 is out of range"):
        _cfg(budget_scale={"OpenDoor": 0})


def test_the_environments_settings_have_one_source_each():
    """EnvParams carries compose.env's fields and stabilize.env's two with their defaults,
    help and ranges (no second copy to drift), and residual_env merges the two sections."""
    import dataclasses

    from stages.compose.config import EnvParams, TaskBEnvParams, residual_env

    fields = {f.name: f for f in dataclasses.fields(EnvParams)}
    for f in dataclasses.fields(TaskBEnvParams):
        assert (fields[f.name].default, fields[f.name].metadata) == (f.default, f.metadata)
    for mine, theirs in (("beta", "beta"), ("stabilizer_episode_steps", "episode_steps")):
        src = next(f for f in dataclasses.fields(StabilizerEnvParams) if f.name == theirs)
        assert (fields[mine].default, fields[mine].metadata) == (src.default, src.metadata)
    stab = StabilizerEnvParams(beta=0.3, episode_steps=25, transition_steps=5)
    task_b = TaskBEnvParams(beta_fingers=0.4, task_b_episode_steps=30, transition_steps=5)
    env = residual_env(stab.beta, stab.episode_steps, stab.transition_steps, task_b)
    assert (env.beta, env.stabilizer_episode_steps, env.beta_fingers) == (0.3, 25, 0.4)
    assert env.task_b_episode_steps == 30 and env.transition_steps == 5
    with pytest.raises(ComposeConfigError, match="stabilizer_episode_steps=5 must exceed"):
        EnvParams(stabilizer_episode_steps=5, transition_steps=5)
    with pytest.raises(ComposeConfigError, match="task_b_episode_steps=5 must exceed"):
        EnvParams(task_b_episode_steps=5, transition_steps=5)


def test_union_mask():
    assert union_mask(["00101", "00111", "00101"]) == "00111"


def test_task_b_item_trains_with_the_loaded_stabilizer(tiny_envs, upstream, tmp_path):
    cfg = _cfg()
    stage = Compose()
    items = stage.plan(cfg, upstream, Path("."))
    for k in (0, 2, 4):  # Task-B of GraspBall, of PickCan, FullRes.
        stage.process(items[k], _ctx(cfg, k, tmp_path / f"s{k}", tmp_path / "cache", upstream))
    given = [stab for _, stab in tiny_envs]
    dirs = upstream["stabilize"].shard_dirs
    obs = np.random.default_rng(0).normal(size=(5, 3)).astype(np.float32)
    for stab, a in zip(given[:2], ("GraspBall", "PickCan"), strict=True):
        assert stab.meta["name"] == f"stabilizer__{a}"
        np.testing.assert_array_equal(stab.act(obs), load_stabilizer(dirs, a).act(obs))
    assert not np.array_equal(given[0].act(obs), given[1].act(obs))  # each its own
    assert given[2] is None  # FullRes.: none
    meta = _meta(tmp_path / "s0", "task_b__GraspBall__OpenDoor")
    assert meta["meta"]["stabilizer"] == "stabilizer__GraspBall"
    assert meta["meta"]["env"]["beta"] == 0.15
    assert "stabilizer" not in _meta(tmp_path / "s4", "fullres__GraspBall__OpenDoor")["meta"]


def test_item_outputs_reader_and_cache(tiny_envs, upstream, tmp_path):
    cfg = _cfg()
    stage = Compose()
    items = stage.plan(cfg, upstream, Path("."))
    k = 0  # task_b__GraspBall__OpenDoor
    shard = tmp_path / "shard"
    res = stage.process(items[k], _ctx(cfg, k, shard, tmp_path / "cache", upstream))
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
    assert pol.meta["kind"] == "task_b" and pol.meta["env"] == items[k].source.env.__dict__
    assert list(residual_dirs([shard])) == ["task_b__GraspBall__OpenDoor"]
    assert not (tmp_path / "cache" / "runs").exists() or not any(
        (tmp_path / "cache" / "runs").iterdir()
    )  # the run's checkpoints are gone once its result is cached
    # the same item in a fresh cache: the same bytes
    again = tmp_path / "again"
    stage.process(items[k], _ctx(cfg, k, again, tmp_path / "cache2", upstream))
    for f in d.rglob("*"):
        if f.is_file():
            assert (again / f.relative_to(shard)).read_bytes() == f.read_bytes(), f
    # with the first cache: restored, not retrained
    n = len(tiny_envs)
    third = tmp_path / "third"
    rec = stage.process(items[k], _ctx(cfg, k, third, tmp_path / "cache", upstream))
    assert len(tiny_envs) == n and rec.payload["timings"] == {}
    assert (third / d.relative_to(shard) / "residual.pt").read_bytes() == (
        d / "residual.pt"
    ).read_bytes()
    out = stage.write_shard([res], ShardContext("compose", cfg, 0, 1, (k, k + 1), shard, {}))
    assert out.counts == {"residuals": 1}
    assert stage.metrics([out.summary])["task_b__GraspBall__OpenDoor"]["env_steps"] == 256


def test_new_stabilizers_retrain_task_b_not_fullres(tiny_envs, upstream, tmp_path):
    """The run key holds the stabilize artifact's id where a stabilizer runs alongside."""
    cfg, stage, cache = _cfg(), Compose(), tmp_path / "cache"
    items = stage.plan(cfg, upstream, Path("."))
    task_b, fullres = items[0], items[4]
    for k, item in ((0, task_b), (4, fullres)):
        stage.process(item, _ctx(cfg, k, tmp_path / "a", cache, upstream))
    n = len(tiny_envs)
    retrained = {"stabilize": stabilize_view(tmp_path / "new", artifact_id="stab-2")}
    rec = stage.process(fullres, _ctx(cfg, 4, tmp_path / "b", cache, retrained))
    assert len(tiny_envs) == n and rec.payload["timings"] == {}  # restored
    new_items = stage.plan(cfg, retrained, Path("."))
    rec = stage.process(new_items[0], _ctx(cfg, 0, tmp_path / "c", cache, retrained))
    assert len(tiny_envs) == n + 1 and rec.payload["timings"]  # trained anew
    hold = _cfg(task_b_stabilizer="hold")
    item = stage.plan(hold, upstream, Path("."))[0]
    stage.process(item, _ctx(hold, 0, tmp_path / "d", cache, upstream))
    assert len(tiny_envs) == n + 2 and tiny_envs[-1][1] is None  # q_hold: another run
    assert "stabilizer" not in _meta(tmp_path / "d", "task_b__GraspBall__OpenDoor")["meta"]


def test_killed_item_resumes_from_its_checkpoint(tiny_envs, upstream, monkeypatch, tmp_path):
    cfg = _cfg()
    stage = Compose()
    items = stage.plan(cfg, upstream, Path("."))
    ref = tmp_path / "ref"
    stage.process(items[0], _ctx(cfg, 0, ref, tmp_path / "c0", upstream))
    kill = {"at": 8 * 3 + 5}  # in iteration 4 of 4 (8 envs x 8 steps): after the it-2 checkpoint

    def make(kind, src, num_envs, stabilizer=None):
        return KilledEnv(kill["at"], num_envs=num_envs)

    monkeypatch.setattr(stage_mod, "make_residual_env", make)
    out = tmp_path / "run"
    with pytest.raises(Interrupted):
        stage.process(items[0], _ctx(cfg, 0, out, tmp_path / "c1", upstream))
    kill["at"] = 10**9
    rec = stage.process(items[0], _ctx(cfg, 0, out, tmp_path / "c1", upstream))
    assert rec.payload["timings"]["resumed_from"] == 2
    name = "residuals/task_b__GraspBall__OpenDoor"
    for f in ("residual.pt", CURVES_FILE, TB_FILE, "summary.json"):
        assert (out / name / f).read_bytes() == (ref / name / f).read_bytes(), f
    assert json.loads((out / name / "summary.json").read_text())["iterations"] == 4


def test_changed_env_settings_train_anew_not_from_the_cache(tiny_envs, upstream, tmp_path):
    stage, cache = Compose(), tmp_path / "cache"
    cfg = _cfg()
    item = stage.plan(cfg, upstream, Path("."))[0]
    stage.process(item, _ctx(cfg, 0, tmp_path / "a", cache, upstream))
    n = len(tiny_envs)
    stage.process(item, _ctx(cfg, 0, tmp_path / "b", cache, upstream))
    assert len(tiny_envs) == n  # the same settings: restored
    other = _cfg(env={"beta_fingers": 0.1})
    item = stage.plan(other, upstream, Path("."))[0]
    rec = stage.process(item, _ctx(other, 0, tmp_path / "c", cache, upstream))
    assert len(tiny_envs) == n + 1 and rec.payload["timings"]
    name = "task_b__GraspBall__OpenDoor"
    meta = json.loads((tmp_path / f"c/residuals/{name}/residual.json").read_text())
    assert meta["meta"]["env"]["beta_fingers"] == 0.1
