"""The primitives stage on one skill with tiny counts, and its bad inputs."""

import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from pipeline.config import build_config
from pipeline.errors import ConfigError
from pipeline.registry import ItemContext, ShardContext, UpstreamView
from stages.contacts.config import ContactsConfig
from stages.datasets import EpisodeDataset
from stages.held.states import LibraryError
from stages.primitives.config import PrimitivesConfig
from stages.primitives.reader import load_base_policy, policy_dirs
from stages.primitives.skill import SkillError
from stages.primitives.stage import EVALUATION_FILE, Primitives


def _upstream(decomposed, held_dir):
    return {
        "decompose": UpstreamView("decompose", (decomposed[0],), ({},), None),
        "contacts": UpstreamView("contacts", (), (), ContactsConfig()),
        "held_states": UpstreamView("held_states", (held_dir,), ({},), None),
    }


TINY = dict(
    skills=("GraspBall",),
    demos=2,
    eval_episodes=2,
    mcap_samples=1,
    policy={"steps": 20, "batch_size": 16, "width": 32, "depth": 1},
    env={"max_steps": 40},
    num_shards=1,
)


@pytest.mark.slow
def test_stage_writes_demos_policy_evaluation_and_mcaps(decomposed, held, tmp_path):
    cfg = build_config(PrimitivesConfig, TINY, "primitives")
    upstream = _upstream(decomposed, held[0])
    stage = Primitives()
    (item,) = stage.plan(cfg, upstream, tmp_path)
    assert item.skill == "GraspBall" and item.references.shape[1] == 28
    out = tmp_path / "shard-00000"
    out.mkdir()
    ictx = ItemContext("primitives", cfg, 0, 0, out, upstream)
    result = stage.process(item, ictx)
    sctx = ShardContext("primitives", cfg, 0, 1, (0, 1), out, upstream)
    shard = stage.write_shard([result], sctx)
    assert shard.counts == {"skills": 1, "demos": 2, "evaluation_episodes": 4}
    rows = pq.read_table(out / EVALUATION_FILE).to_pylist()
    assert [r["controller"] for r in rows] == ["expert", "expert", "policy", "policy"]
    # 40 steps are too few to lift: every episode fails with a reason, none succeeds
    assert all(not r["success"] and r["failure_reason"] for r in rows)
    ds = EpisodeDataset([out])
    assert ds.num_episodes == 2
    info = json.loads((out / "meta" / "info.json").read_text())
    assert info["features"]["observation.state"]["shape"] == [37]
    assert sorted(p.name for p in (out / "mcap").iterdir()) == [
        "GraspBall_expert_0000.mcap",
        "GraspBall_policy_0000.mcap",
    ]
    metrics = stage.metrics([shard.summary])
    assert metrics["GraspBall"]["expert"]["episodes"] == 2
    assert metrics["GraspBall"]["policy"]["ci95"][0] == 0.0
    assert set(policy_dirs([out])) == {"GraspBall"}
    policy = load_base_policy([out], "GraspBall")
    assert policy.act(np.zeros((2, 37))).shape == (28,)
    with pytest.raises(SkillError, match="no base policy of skill 'PickCan'"):
        load_base_policy([out], "PickCan")
    # the same item again: the same demonstrations and evaluation (pure function of inputs)
    again = tmp_path / "again"
    again.mkdir()
    r2 = stage.process(item, ItemContext("primitives", cfg, 0, 0, again, upstream))
    for a, b in zip(result.payload["demos"], r2.payload["demos"], strict=True):
        np.testing.assert_array_equal(a.obs, b.obs)
    assert json.dumps(result.payload["rows"]) == json.dumps(r2.payload["rows"])


def test_unknown_skill_and_missing_held_states_are_one_line_errors(decomposed, held, tmp_path):
    with pytest.raises(ConfigError, match="unknown skill 'OpenDoorX'") as e:
        build_config(PrimitivesConfig, {"skills": ["OpenDoorX"]}, "primitives")
    assert "\n" not in str(e.value) and "GraspBall" in str(e.value)
    with pytest.raises(ConfigError, match=r"execute \(9\) must be <= .*horizon \(8\)"):
        build_config(PrimitivesConfig, {"policy": {"execute": 9}}, "primitives")
    mixed = {"skills": ["GraspBall", "PushButton"], "num_shards": 1}  # 37- and 33-D demos
    with pytest.raises(ConfigError, match=r"num_shards=1 with Task-A and Task-B .* = 2") as e:
        build_config(PrimitivesConfig, mixed, "primitives")
    assert "\n" not in str(e.value)
    cfg = build_config(PrimitivesConfig, {"skills": ["PickCan"]}, "primitives")
    empty = tmp_path / "held" / "shard-00000"
    empty.mkdir(parents=True)
    with pytest.raises(LibraryError, match="no held state for skill 'PickCan'"):
        Primitives().plan(cfg, _upstream(decomposed, empty), tmp_path)


@pytest.mark.slow
def test_a_task_b_skill_needs_no_object_and_writes_a_checked_mcap(decomposed, held, tmp_path):
    """A Task-B shard: the fixture world (no object, no held states read), demonstrations,
    policy, evaluation and Foxglove MCAP samples with the fixture's state and contacts."""
    from tests.stages.sim.mcap.checks import check_episode

    settings = dict(TINY, skills=("PushButton",), demos=2, env={"max_steps": 100})
    cfg = build_config(PrimitivesConfig, settings, "primitives")
    upstream = _upstream(decomposed, held[0])
    stage = Primitives()
    (item,) = stage.plan(cfg, upstream, tmp_path)
    out = tmp_path / "shard-00000"
    out.mkdir()
    result = stage.process(item, ItemContext("primitives", cfg, 0, 0, out, upstream))
    stage.write_shard([result], ShardContext("primitives", cfg, 0, 1, (0, 1), out, upstream))
    rows = pq.read_table(out / EVALUATION_FILE).to_pylist()
    experts = [r for r in rows if r["controller"] == "expert"]
    assert len(experts) == 2 and all(r["success"] for r in experts), experts
    for controller in ("expert", "policy"):
        report = check_episode(
            out / "mcap" / f"PushButton_{controller}_0000.mcap",
            require_topics=("/tf", "/fixture/state", "/contacts"),
            require_metadata=("skill", "controller", "success"),
        )
        assert report.channels["/fixture/state"].message_count > 0
    assert EpisodeDataset([out]).num_episodes == 2


@pytest.mark.slow
def test_the_training_seed_moves_demos_and_training_not_the_evaluation_episodes(
    decomposed, held, tmp_path
):
    """train_seed draws the demonstrations, DAgger rollouts and training; the evaluation
    episodes stay seed's (the expert's rows are the same), so seeds can be compared on them."""
    base = build_config(
        PrimitivesConfig, dict(TINY, dagger={"rounds": 1, "episodes": 1, "steps": 5}), "primitives"
    )
    assert base.train_seed == -1 and base.training_seed == base.seed == 0
    other = build_config(
        PrimitivesConfig,
        dict(TINY, train_seed=3, dagger={"rounds": 1, "episodes": 1, "steps": 5}),
        "primitives",
    )
    assert other.training_seed == 3
    upstream = _upstream(decomposed, held[0])
    stage = Primitives()
    (item,) = stage.plan(base, upstream, tmp_path)
    outs = []
    for name, cfg in (("base", base), ("other", other)):
        d = tmp_path / name
        d.mkdir()
        outs.append(stage.process(item, ItemContext("primitives", cfg, 0, 0, d, upstream)).payload)
    a, b = outs
    expert = [[r for r in o["rows"] if r["controller"] == "expert"] for o in outs]
    assert json.dumps(expert[0]) == json.dumps(expert[1])
    assert not np.array_equal(a["demos"][0].obs[0], b["demos"][0].obs[0])
    assert len(a["dagger"]) == len(b["dagger"]) == 1
    assert len(a["losses"]) == len(b["losses"]) == 20 + 5  # the round's steps follow BC's
    assert a["losses"] != b["losses"]
