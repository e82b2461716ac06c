"""The release stage on real held states: statistics, physics, masks, bad input."""

import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from pipeline.registry import ItemContext, UpstreamView
from stages.held.skills import SkillError
from stages.held.states import LibraryError
from stages.release.config import TASK_B, ReleaseConfig
from stages.release.stage import Release

REPO = Path(__file__).resolve().parents[3]


def test_statistics_are_rates_consistent_with_the_trials(release_run):
    cfg, items, results, shard, out, gathered = release_run
    trials = pq.read_table(out / "trials.parquet").to_pylist()
    assert len(trials) == 2 * 32 * cfg.trials_per_mask
    table = pq.read_table(gathered / "mask_table.parquet").to_pylist()
    assert len(table) == 2 * 32
    for row in table:
        mine = [t for t in trials if t["skill"] == row["skill"] and t["mask"] == row["mask"]]
        assert row["trials"] == len(mine) == cfg.trials_per_mask
        assert 0.0 <= row["retention"] <= 1.0 and 0.0 <= row["clean_release"] <= 1.0
        assert row["retention"] == pytest.approx(np.mean([t["retained"] for t in mine]))
        assert row["clean_release"] == pytest.approx(np.mean([t["clean"] for t in mine]))
        assert row["released_fingers"] == row["mask"].count("0")
    assert Release().metrics([shard.summary])["GraspBall"]["11111"]["retention"] == next(
        r["retention"] for r in table if r["skill"] == "GraspBall" and r["mask"] == "11111"
    )


def test_releasing_everything_drops_and_keeping_everything_holds(release_run):
    *_, out, gathered = release_run
    table = {
        (r["skill"], r["mask"]): r
        for r in pq.read_table(gathered / "mask_table.parquet").to_pylist()
    }
    for skill in ("GraspBall", "PourMug"):
        assert table[(skill, "00000")]["retention"] == 0.0
        assert table[(skill, "11111")]["retention"] == 1.0
        assert table[(skill, "00000")]["open_fraction"] > 0.9  # nothing blocks open fingers
        assert (
            table[(skill, "00000")]["clean_release"] == 0.0
        )  # a dropped object is no clean release
        assert table[(skill, "11111")]["clean_release"] == 1.0  # nothing released, nothing moved
    # clean release discriminates masks and is never above retention
    clean = [r["clean_release"] for r in table.values()]
    assert len(set(clean)) > 1
    assert all(r["clean_release"] <= r["retention"] for r in table.values())
    trials = pq.read_table(out / "trials.parquet").to_pylist()
    dropped = [t["displacement"] for t in trials if t["mask"] == "00000"]
    assert min(dropped) > 0.05  # the object fell, it did not just wobble


def test_residual_dexterity_is_the_free_share_of_the_released_joint_ranges(release_run):
    *_, out, gathered = release_run
    table = {
        (r["skill"], r["mask"]): r
        for r in pq.read_table(gathered / "mask_table.parquet").to_pylist()
    }
    for (_skill, mask), r in table.items():
        if mask == "11111":
            assert np.isnan(r["residual_dexterity"])  # nothing released
        else:
            assert 0.0 <= r["residual_dexterity"] <= 1.0
    for skill in ("GraspBall", "PourMug"):
        # with the object dropped nothing blocks the open hand high above the table
        assert table[(skill, "00000")]["residual_dexterity"] > 0.95
    # a held object blocks part of the released fingers' ranges: the free share differs by mask
    free = [r["residual_dexterity"] for r in table.values() if r["mask"] != "11111"]
    assert min(free) < max(free) - 0.05


def test_first_trial_of_each_shard_is_a_valid_mcap_that_replays_the_row(release_run):
    from tests.stages.sim.mcap.checks import check_episode

    cfg, items, results, shard, out, _ = release_run
    (name,) = shard.summary["mcap"]
    report = check_episode(
        out / name,
        require_topics=("/tf", "/contacts", "/fingers/force", "/object/displacement"),
        require_metadata=("skill", "mask", "retained", "clean"),
    )
    first = results[0].payload[1][0]
    assert report.metadata["episode"]["mask"] == first["mask"] == "00000"
    assert report.metadata["episode"]["retained"] == str(first["retained"])
    steps = round((cfg.trial.horizon_seconds + cfg.trial.settle_seconds) / 0.002)
    assert report.channels["/tf"].message_count == steps // 10


def test_one_mask_json_per_pair_with_exclusive_ownership(release_run):
    cfg, *_, out, gathered = release_run
    assert not (out / "masks").exists()  # stage-level outputs live in gathered/ only
    for skill in cfg.skills:
        for task_b in TASK_B:
            path = gathered / "masks" / f"{skill}__{task_b}" / "mask.json"
            doc = json.loads(path.read_text())
            a, b = np.array(doc["task_a_action_mask"]), np.array(doc["task_b_action_mask"])
            assert a.shape == b.shape == (28,)
            assert np.all(a + b == 1) and np.all(b[:6] == 1)
            assert doc["mask"].count("0") >= cfg.selector.min_released
            assert len(doc["task_b_fingers"]) == doc["mask"].count("0")
            assert (gathered / "prompts" / f"{skill}__{task_b}.md").is_file()


def test_three_shards_gather_the_same_outputs_as_one(release_run, held_upstream, tmp_path):
    from pipeline.registry import ShardContext
    from pipeline.runner import shard_range

    cfg, items, results, _, _, gathered = release_run
    upstream, _ = held_upstream
    stage = Release()
    dirs = []
    for k in range(3):
        lo, hi = shard_range(len(items), k, 3)
        d = tmp_path / f"shard-{k:05d}"
        d.mkdir()
        stage.write_shard(results[lo:hi], ShardContext("release", cfg, k, 3, (lo, hi), d, upstream))
        dirs.append(d)
    assert len(pq.read_table(dirs[0] / "trials.parquet")) < len(items) * cfg.chunk_size
    out = tmp_path / "gathered"
    out.mkdir()
    summary = stage.gather(dirs, cfg, upstream, out)
    assert summary["trials"] == 2 * 32 * cfg.trials_per_mask and len(summary["chosen"]) == 8
    one = sorted(p.relative_to(gathered) for p in gathered.rglob("*") if p.is_file())
    three = sorted(p.relative_to(out) for p in out.rglob("*") if p.is_file())
    assert one == three and len(one) == 1 + 8 + 8
    for rel in one:
        assert (gathered / rel).read_bytes() == (out / rel).read_bytes(), rel


def test_trials_do_not_depend_on_the_chunking(release_run, held_upstream):
    cfg, items, results, *_ = release_run
    upstream, root = held_upstream
    stage = Release()
    rechunked = ReleaseConfig(
        skills=cfg.skills, trials_per_mask=cfg.trials_per_mask, chunk_size=7, held_source="ik"
    )
    other = stage.plan(rechunked, upstream, REPO)
    assert len(other) > len(items)
    rows = []
    for k, item in enumerate(other[:6]):  # the first 42 trials are enough to compare
        ctx = ItemContext("release", rechunked, k, k, root, upstream)
        rows += stage.process(item, ctx).payload[1]
    first = [row for r in results for row in r.payload[1]][: len(rows)]
    assert rows == first


def test_bad_inputs_give_clear_errors(held_upstream, tmp_path):
    upstream, _ = held_upstream
    with pytest.raises(SkillError, match="unknown Task-A skill 'Juggle'"):
        ReleaseConfig(skills=("Juggle",))
    empty = {**upstream, "held_states": UpstreamView("held_states", (tmp_path,), ({},), None)}
    with pytest.raises(LibraryError, match="no held state for skill 'GraspBall'"):
        Release().plan(ReleaseConfig(skills=("GraspBall",), held_source="ik"), empty, REPO)
