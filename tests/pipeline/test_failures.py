"""One item's exception is a rejection of that item, for every stage (pipeline.failures)."""

import json

import pytest

from pipeline import artifacts
from pipeline.errors import UsageError
from pipeline.executors import LocalExecutor
from pipeline.runner import run_stage
from tests.pipeline.test_cli import cli
from tests.pipeline.test_runner import spec


def events_of(shard):
    return [json.loads(x) for x in (shard / "events.jsonl").read_text().splitlines()]


@pytest.mark.parametrize("error", ["InputError", "ZeroDivisionError"])
def test_one_failing_item_is_a_rejection_and_the_rest_is_published(toy, tmp_path, error):
    rep = run_stage(spec(toy, tmp_path, set={"fail_on": 4, "fail_with": error}))[0]
    m = artifacts.verify_shard(rep.path)
    assert m["rejected_by_reason"] == {f"error: {error}": 1}
    assert m["counts"] == {"items": 9, "accepted": 9, "rejected": 1}
    assert m["failures"] == [
        {"index": 4, "key": "item-4", "reason": f"item-4: {error}: item-4: bad input on purpose"}
    ]
    values = json.loads((rep.path / "values.json").read_text())
    assert sorted(values) == sorted(f"item-{i}" for i in range(10) if i != 4)
    (ev,) = [e for e in events_of(rep.path) if e["event"] == "rejected"]
    assert ev["key"] == "item-4" and ev["reason"] == f"error: {error}"
    assert "Traceback" in ev["traceback"] and "toy_stages.py" in ev["traceback"]


def test_failures_do_not_depend_on_the_worker_count(toy, tmp_path):
    one = run_stage(spec(toy, tmp_path / "one", set={"fail_on": 3}))[0].manifest
    with LocalExecutor(2) as ex:
        two = run_stage(spec(toy, tmp_path / "two", set={"fail_on": 3}), ex)[0].manifest
    assert one["artifact_id"] == two["artifact_id"]
    assert one["failures"] == two["failures"] and len(one["failures"]) == 1


@pytest.mark.parametrize(
    "error, raised", [("MemoryError", MemoryError), ("UsageError", UsageError)]
)
def test_memory_and_usage_errors_still_abort(toy, tmp_path, error, raised):
    with pytest.raises(raised):
        run_stage(spec(toy, tmp_path, set={"fail_on": 2, "fail_with": error}))
    assert not list((tmp_path / "toy_numbers").glob("shard-*"))
    assert not list((tmp_path / "toy_numbers").glob(".tmp-*"))


def test_cli_summary_names_every_failed_item_and_strict_exits_1(toy, tmp_path):
    data = tmp_path / "data"
    out = cli(
        "toy_numbers",
        "--set",
        "toy_numbers.fail_on=2",
        "--set",
        "toy_numbers.num_shards=2",
        params=toy,
        data=data,
    )
    assert out.returncode == 0, out.stderr
    assert "toy_numbers: 1 item(s) failed" in out.stderr
    assert "shard 0 item 2: item-2: InputError: item-2: bad input on purpose" in out.stderr
    assert "Traceback" not in out.stderr
    assert len(artifacts.verify_tree(data / "toy_numbers")) == 2
    strict = cli(
        "toy_numbers",
        "--set",
        "toy_numbers.fail_on=2",
        "--set",
        "toy_numbers.num_shards=2",
        "--strict",
        params=toy,
        data=data,
    )
    # the shards are up to date, yet their failures are reported again and fail a strict run
    assert strict.returncode == 1 and "up to date" in strict.stderr
    assert "shard 0 item 2: item-2" in strict.stderr
    clean = cli("toy_numbers", "--strict", params=toy, data=data)
    assert clean.returncode == 0 and "failed" not in clean.stderr


def test_traceback_flag_and_debug_env_print_the_full_trace(toy, tmp_path, monkeypatch):
    quiet = cli("toy_numbers", "--set", "toy_numbers.fail_on=-2", params=toy, data=tmp_path / "a")
    assert quiet.returncode == 1 and "Traceback" not in quiet.stderr
    loud = cli(
        "toy_numbers",
        "--set",
        "toy_numbers.fail_on=-2",
        "--traceback",
        params=toy,
        data=tmp_path / "b",
    )
    assert loud.returncode == 1 and "Traceback (most recent call last)" in loud.stderr
    assert "toy_stages.py" in loud.stderr and "all 10 items failed" in loud.stderr
    # a bug outside any item (here in write_shard): one line naming the place, not a trace
    bug = cli("toy_numbers", "--set", "toy_numbers.fail_on=-3", params=toy, data=tmp_path / "c")
    assert bug.returncode == 1 and "Traceback" not in bug.stderr
    (line,) = bug.stderr.strip().splitlines()
    assert line.startswith("error: KeyError: 'no such column' (at toy_stages.py:")
    assert "--traceback" in line
    assert not list((tmp_path / "c" / "toy_numbers").glob("shard-*"))
    monkeypatch.setenv("DEXFORGE_DEBUG", "1")
    env = cli("toy_numbers", "--set", "toy_numbers.fail_on=-3", params=toy, data=tmp_path / "d")
    assert env.returncode == 1 and "Traceback (most recent call last)" in env.stderr
