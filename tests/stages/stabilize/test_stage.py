"""The stabilize stage's plan, items and config (on the tiny TargetEnv in place of the
stabilizer environment, which tests/stages/compose/test_envs.py runs for real), and its
artifact read back by the compose stage's plan."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import stages.stabilize.stage as stage_mod
from pipeline.config import build_config
from pipeline.registry import ItemContext, ShardContext, UpstreamView, item_seed
from stages.compose.config import ComposeConfig, StabilizeConfig, StabilizeConfigError
from stages.compose.envs import EnvSource
from stages.compose.stage import Compose
from stages.stabilize.reader import load_stabilizer, stabilizer_summary
from stages.stabilize.stage import Stabilize
from tests.stages.compose.tiny_env import TargetEnv

TINY_PPO = {"num_envs": 8, "num_steps_per_env": 8, "iterations": 2, "checkpoint_every": 2}


def _cfg(**kw) -> StabilizeConfig:
    base = {"task_a": ["GraspBall", "PickCan"], "task_b": ["OpenDoor"], "ppo": TINY_PPO}
    return build_config(StabilizeConfig, {**base, **kw}, "stabilize", StabilizeConfigError)


@pytest.fixture
def tiny_envs(monkeypatch):
    made = []

    def source(kind, a, b, task_bs, upstream, env):
        return EnvSource(a, task_bs[0], tuple(task_bs), None, {}, (), "ik", Path("."), (), env)

    def make(kind, src, num_envs, stabilizer=None):
        made.append((kind, src, stabilizer))
        return TargetEnv(num_envs)

    monkeypatch.setattr(stage_mod, "env_source", source)
    monkeypatch.setattr(stage_mod, "make_residual_env", make)
    return made


def test_plan_one_stabilizer_per_task_a_and_kind(tiny_envs):
    cfg = _cfg(kinds=["stabilizer_nofinger", "stabilizer"], env={"beta": 0.3})
    items = Stabilize().plan(cfg, {}, Path("."))
    assert [i.name for i in items] == [
        "stabilizer__GraspBall",
        "stabilizer__PickCan",
        "stabilizer_nofinger__GraspBall",
        "stabilizer_nofinger__PickCan",
    ]  # PER_SKILL order, whatever the listing's
    assert all(i.task_b is None and i.stabilizer is None for i in items)
    assert items[0].source.stabilizer_pairs == ("OpenDoor",)  # the masks it unites
    env = items[0].source.env
    assert (env.beta, env.stabilizer_episode_steps, env.transition_steps) == (0.3, 40, 10)
    assert [i.name for i in Stabilize().plan(_cfg(), {}, Path("."))] == [
        "stabilizer__GraspBall",
        "stabilizer__PickCan",
    ]


def test_config_refusals():
    with pytest.raises(StabilizeConfigError, match="stabilize.kinds"):
        _cfg(kinds=["task_b"])  # the compose stage's
    with pytest.raises(StabilizeConfigError, match="stabilize.task_a: unknown skill 'OpenDoor'"):
        _cfg(task_a=["OpenDoor"])
    with pytest.raises(StabilizeConfigError, match="stabilize.env.episode_steps=10 must exceed"):
        _cfg(env={"episode_steps": 10})
    with pytest.raises(StabilizeConfigError, match="stabilize.ppo.num_mini_batches"):
        _cfg(ppo={**TINY_PPO, "num_envs": 3, "num_steps_per_env": 3})


def test_items_write_stabilizers_compose_reads(tiny_envs, tmp_path):
    cfg = _cfg(env={"beta": 0.25})
    stage = Stabilize()
    items = stage.plan(cfg, {}, Path("."))
    shard = tmp_path / "stabilize" / "shard-00000"
    results = []
    for k, item in enumerate(items):
        ctx = ItemContext(
            "stabilize", cfg, k, item_seed(cfg.seed, k), shard, {}, tmp_path / "cache", "."
        )
        results.append(stage.process(item, ctx))
    assert [kind for kind, _, stab in tiny_envs] == ["stabilizer"] * 2
    assert all(stab is None for _, _, stab in tiny_envs)  # nothing runs alongside
    pol = load_stabilizer([shard], "PickCan")
    assert pol.meta["kind"] == "stabilizer" and pol.meta["task_a"] == "PickCan"
    assert pol.meta["env"] == {"beta": 0.25, "episode_steps": 40, "transition_steps": 10}
    assert stabilizer_summary([shard], "PickCan")["env_steps"] == 2 * 64
    out = stage.write_shard(results, ShardContext("stabilize", cfg, 0, 1, (0, 2), shard, {}))
    assert out.counts == {"residuals": 2}
    assert set(stage.metrics([out.summary])) == {"stabilizer__GraspBall", "stabilizer__PickCan"}
    assert stage.item_cost(items[0], cfg) == 2 * 64
    # the compose stage's plan finds them and takes the stabilizer's bound
    view = UpstreamView("stabilize", (shard,), ({"artifact_id": "x"},), cfg)
    compose_cfg = ComposeConfig(task_a=("PickCan",), task_b=("OpenDoor",), kinds=("task_b",))
    (item,) = Compose().plan(compose_cfg, {"stabilize": view, **_compose_upstream()}, Path("."))
    assert item.stabilizer == shard / "residuals" / "stabilizer__PickCan"
    assert item.source.env.beta == 0.25
    assert json.loads((item.stabilizer / "residual.json").read_text())["meta"]["kind"] == (
        "stabilizer"
    )


def _compose_upstream() -> dict:
    """The views compose's env_source reads (the release config's held source, a gathered
    directory, the shard lists); env_source only collects paths, it opens nothing."""
    from stages.contacts.config import ContactsConfig
    from stages.release.config import ReleaseConfig

    def view(name, cfg=None, gathered=None):
        return UpstreamView(name, (), (), cfg, gathered)

    return {
        "release": view("release", ReleaseConfig(), Path("/nonexistent/gathered")),
        "held_policy": view("held_policy"),
        "held_states": view("held_states"),
        "contacts": view("contacts", ContactsConfig()),
        "decompose": view("decompose"),
        "primitives": view("primitives"),
    }
