"""The composite stage end to end on tiny inputs: plan, real rollouts (frozen random base
policies, so every Task A times out), shard files, gather, tables; and chunking does not change
the records."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from pipeline.registry import ItemContext, ShardContext, UpstreamView
from stages.compose.config import ComposeConfig, StabilizeConfig
from stages.composite.config import CompositeConfig, SelectorStudy
from stages.composite.stage import Composite
from stages.contacts.config import ContactsConfig
from stages.primitives.config import PrimitivesConfig, SkillEnvParams
from stages.primitives.policy import save_policy
from stages.release.config import ReleaseConfig
from stages.release.masks import all_masks, mask_name
from stages.release.trials import MaskStats
from tests.dvc_rules import REPO
from tests.stages.compose.cenv_fixtures import compose_inputs  # noqa: F401
from tests.stages.compose.test_runtime import _random_policy

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def upstream(compose_inputs, tmp_path_factory):  # noqa: F811
    scene_cfg, objects, held_shard, gathered = compose_inputs
    root = tmp_path_factory.mktemp("composite_up")
    prim = root / "primitives" / "shard-00000"
    for skill, dim in (("GraspBall", 37), ("PushButton", 33)):
        save_policy(prim / "policies" / skill, skill, _random_policy(skill, dim).net, execute=2)
    rows = [
        {"skill": s, "controller": "policy", "success": k < 3, "steps": 1}
        for s in ("GraspBall", "PushButton")
        for k in range(4)
    ]
    pq.write_table(pa.Table.from_pylist(rows), prim / "evaluation.parquet")
    stats = [
        MaskStats("GraspBall", mask_name(m), 4, 1.0 if mask_name(m) == "00101" else 0.5, 1.0,
                  mask_name(m).count("0"), 0, 1.0, math.nan)
        for m in all_masks(5)
    ]  # fmt: skip
    pq.write_table(
        pa.Table.from_pylist([s._asdict() for s in stats]), gathered / "mask_table.parquet"
    )
    decompose = next(iter(objects.values())).parent.parent

    def view(stage, cfg, dirs=(), g=None):
        return UpstreamView(stage, tuple(dirs), (), cfg, g)

    return {
        "decompose": view("decompose", None, [decompose]),
        "contacts": view("contacts", ContactsConfig()),  # its scene: the fixture's SceneConfig()
        "held_states": view("held_states", None, [held_shard]),
        "held_policy": view("held_policy", None),
        "primitives": view("primitives", PrimitivesConfig(env=SkillEnvParams(max_steps=6)), [prim]),
        "release": view("release", ReleaseConfig(held_source="ik"), g=gathered),
        "stabilize": view("stabilize", StabilizeConfig(task_a=("GraspBall",))),
        "compose": view("compose", ComposeConfig(task_a=("GraspBall",), task_b=("PushButton",))),
    }


def _run(cfg, upstream, out):
    stage = Composite()
    items = stage.plan(cfg, upstream, REPO)
    results = [
        stage.process(it, ItemContext("composite", cfg, k, 0, out, upstream))
        for k, it in enumerate(items)
    ]
    shard = stage.write_shard(
        results, ShardContext("composite", cfg, 0, 1, (0, len(items)), out, upstream)
    )
    (out / "manifest.json").write_text(json.dumps({"summary": shard.summary}))
    return items, shard


def test_stage_end_to_end(upstream, tmp_path):
    study = SelectorStudy(pairs=("GraspBall/PushButton",), kinds=("heuristic",))
    cfg = CompositeConfig(
        methods=("frozen", "decomp"), seeds=2, rollouts_per_seed=1, chunk_size=1,
        selectors=study, mcap_pairs=(),
    )  # fmt: skip
    out = tmp_path / "shard"
    out.mkdir()
    items, shard = _run(cfg, upstream, out)
    assert len(items) == 2  # one Task A, two rollouts of one per chunk
    records = shard.summary["records"]
    assert len(records) == 2 * 2 + 2  # 2 rows x 2 rollouts + the selector's Decomp. rows
    assert all(r["failure_mode"] == "init_fail" and not r["success"] for r in records)
    sel = [r for r in records if r["selector"] == "heuristic"]
    assert sel and all(r["copied"] and r["mask"] == "00101" for r in sel)  # the release mask
    assert shard.summary["standalone"] == {"GraspBall": 0.75, "PushButton": 0.75}
    gathered = tmp_path / "gathered"
    gathered.mkdir()
    summary = Composite().gather([out], cfg, upstream, gathered, REPO)
    assert summary["rollouts"] == 6
    table = (gathered / "table.md").read_text()
    assert "| Decomp. | 0.0 [" in table and "| GraspBall/PushButton | heuristic | 00101 |" in table
    assert "reads the preserved fingers as measured (compose.env.task_b_view)" in table
    metrics = json.loads((gathered / "metrics.json").read_text())
    assert metrics["rows"]["frozen"]["failures"]["counts"]["init_fail"] == 2
    assert Composite().metrics([shard.summary])["decomp"]["success_rate"] == 0.0
    # two rollouts in one chunk: the same records
    again = tmp_path / "again"
    again.mkdir()
    _, one = _run(dataclasses.replace(cfg, chunk_size=2), upstream, again)
    plain = [json.dumps(r, sort_keys=True, default=str) for r in one.summary["records"]]
    assert sorted(plain) == sorted(json.dumps(r, sort_keys=True, default=str) for r in records)
    assert np.isfinite(shard.timings["cpu_s"])
