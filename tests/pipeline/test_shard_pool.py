import json

import pytest

from pipeline import artifacts
from pipeline.errors import InputError
from pipeline.executors import LocalExecutor
from pipeline.runner import run_stage
from pipeline.shard_pool import items_makespan, lpt_makespan, lpt_order, side_by_side
from tests.pipeline.test_runner import all_values, spec


def test_schedule_choice_follows_the_expected_costs():
    assert lpt_order({0: 1.0, 1: 5.0, 2: 5.0, 3: 2.0}) == [1, 2, 3, 0]
    assert lpt_makespan([3, 3, 2, 2, 2], 2) == 7  # 3+2+2 | 3+2
    assert items_makespan([[4, 1], [1, 1]], 2) == 4 + 1
    # train: one model per shard -> shards side by side
    assert side_by_side([[10.0], [1.0], [1.0], [1.0], [3.0]], 2)
    # many equal items per shard: items spread over the workers do as well -> one by one
    assert not side_by_side([[1.0] * 10] * 4, 2)
    assert not side_by_side([[1.0]] * 5, 1)  # one worker
    assert not side_by_side([[1.0]], 4)  # one shard


def events(path):
    return [json.loads(x) for x in (path / "events.jsonl").read_text().splitlines()]


def test_shards_side_by_side_give_the_serial_artifacts_longest_first(toy, tmp_path):
    sec = {"n_items": 4, "num_shards": 4, "costs": [1, 2, 3, 4], "sleep": 0.5}
    serial = run_stage(spec(toy, tmp_path / "serial", set=sec))
    with LocalExecutor(2) as ex:
        assert list(ex.map(abs, [-1, -2])) == [1, 2]  # both workers started before the shards
        pooled = run_stage(spec(toy, tmp_path / "pooled", set=sec), ex)
    assert [r.shard for r in pooled] == [0, 1, 2, 3]  # reports in shard order, none lost
    assert [r.manifest["artifact_id"] for r in pooled] == [
        r.manifest["artifact_id"] for r in serial
    ]
    assert all_values(tmp_path / "pooled") == all_values(tmp_path / "serial")
    assert len(all_values(tmp_path / "pooled")) == 4
    starts, ends = {}, {}
    for r in pooled:
        ev = events(r.path)
        assert ev[0]["workers"] == 1  # each shard's items ran serially in its worker
        starts[r.shard], ends[r.shard] = ev[0]["t"], ev[-1]["t"]
    assert max(starts[3], starts[2]) < min(starts[1], starts[0])  # longest expected first
    assert starts[2] < ends[3] and starts[3] < ends[2]  # side by side
    with LocalExecutor(2) as ex:  # workers version the stage like the main process
        assert all(r.skipped for r in run_stage(spec(toy, tmp_path / "pooled", set=sec), ex))


def test_item_order_within_a_shard_is_kept_when_shards_run_side_by_side(toy, tmp_path):
    # 2 shards of 3 items, the last of each costing most: the shards run side by side
    sec = {"n_items": 6, "num_shards": 2, "costs": [1, 1, 10]}
    with LocalExecutor(2) as ex:
        pooled = run_stage(spec(toy, tmp_path, set=sec), ex)
    assert [events(r.path)[0]["workers"] for r in pooled] == [1, 1]
    serial = run_stage(spec(toy, tmp_path / "serial", set=sec))
    for p, s in zip(pooled, serial, strict=True):
        assert (p.path / "order.txt").read_text() == (s.path / "order.txt").read_text()
        assert p.manifest["artifact_id"] == s.manifest["artifact_id"]


def test_a_failing_shard_in_a_worker_keeps_the_finished_ones(toy, tmp_path):
    sec = {"n_items": 4, "num_shards": 4, "fail_on": 0}
    with LocalExecutor(2) as ex, pytest.raises(InputError, match="item-0: bad input"):
        run_stage(spec(toy, tmp_path, set=sec), ex)
    root = tmp_path / "toy_numbers"
    assert not [p for p in root.iterdir() if p.name.startswith(".tmp")]
    kept = sorted(root.glob("shard-*"))
    for d in kept:
        artifacts.verify_shard(d)
    assert root / "shard-00000" not in kept
    with LocalExecutor(2) as ex:
        again = run_stage(spec(toy, tmp_path, set={**sec, "fail_on": -1}), ex)
    assert [r.shard for r in again] == [0, 1, 2, 3]
    assert len(all_values(tmp_path)) == 4
