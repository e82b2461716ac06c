"""Artifact ids are pure functions of inputs, params and code; --verify checks manifest fields."""

import json

import pytest

from pipeline import artifacts
from pipeline.errors import ArtifactError
from pipeline.executors import LocalExecutor
from pipeline.runner import gather_stage, run_stage
from tests.pipeline.test_cli import cli
from tests.pipeline.test_runner import spec


def ids(data, stage):
    return [m["artifact_id"] for m in artifacts.verify_tree(data / stage)]


def test_clean_runs_in_other_directories_and_worker_counts_give_the_same_ids(toy, tmp_path):
    sec = {"num_shards": 2}
    run_stage(spec(toy, tmp_path / "a" / "data", set=sec))
    run_stage(spec(toy, tmp_path / "a" / "data", stage="toy_total", set=sec))
    with LocalExecutor(2) as ex:
        run_stage(spec(toy, tmp_path / "elsewhere" / "b", set=sec), ex)
        run_stage(spec(toy, tmp_path / "elsewhere" / "b", stage="toy_total", set=sec), ex)
    a, b = tmp_path / "a" / "data", tmp_path / "elsewhere" / "b"
    # the runs differ in their wall-clock data (timings, the timing file, events) ...
    ma = json.loads((a / "toy_numbers" / "shard-00000" / "manifest.json").read_text())
    mb = json.loads((b / "toy_numbers" / "shard-00000" / "manifest.json").read_text())
    assert ma["timings"] != mb["timings"] and ma["timings"]["stage"]["at"]
    assert ma["files"]["report.txt"]["sha256"] != mb["files"]["report.txt"]["sha256"]
    # ... but not in identity: every shard, the gathered output and the downstream stage agree
    assert ids(a, "toy_numbers") == ids(b, "toy_numbers")
    assert ids(a, "toy_total") == ids(b, "toy_total")
    ga = artifacts.verify_shard(a / "toy_numbers" / "gathered")["artifact_id"]
    assert ga == artifacts.verify_shard(b / "toy_numbers" / "gathered")["artifact_id"]
    # and a forced rerun (a kill + rerun, a fresh machine) reproduces them
    run_stage(spec(toy, a, set=sec, force=True))
    assert ids(a, "toy_numbers") == ids(b, "toy_numbers")


def edit_manifest(shard, change, fix_id=False):
    path = shard / "manifest.json"
    m = json.loads(path.read_text())
    change(m)
    if fix_id:
        m["artifact_id"] = artifacts.artifact_id(m)
    path.write_text(json.dumps(m))


@pytest.mark.parametrize(
    "field, change",
    [
        ("counts", lambda m: m["counts"].update(accepted=99)),
        ("summary", lambda m: m["summary"].update(sum=1.5)),
        ("params", lambda m: m["params"]["toy_numbers"].update(n_items=3)),
        (
            "rejected_by_reason",
            lambda m: (m["rejected_by_reason"].update(other=1), m["counts"].update(rejected=1)),
        ),
    ],
)
def test_an_edited_manifest_field_fails_verify(toy, tmp_path, field, change):
    data = tmp_path / "data"
    run_stage(spec(toy, data))
    edit_manifest(data / "toy_numbers" / "shard-00000", change)
    out = cli("--verify", str(data / "toy_numbers"))
    assert out.returncode == 1
    assert "manifest.json: artifact id does not match its contents" in out.stderr


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda m: m["counts"].update(rejected=2), "counts.rejected' is 2, but rejected_by_reason"),
        (lambda m: m["counts"].update(accepted=99), "differ from those the run reported"),
        (
            lambda m: m.update(item_range=[0, 12]),
            "covers 12 items, events.jsonl records 6 accepted and 4 rejected",
        ),
        (
            lambda m: m.update(
                rejected_by_reason={"divisible": 3}, counts={**m["counts"], "rejected": 3}
            ),
            "differs from the rejections in events.jsonl",
        ),
        (lambda m: m["shard"].update(index="0"), "manifest field 'shard' must be"),
        (lambda m: m["files"]["values.json"].update(size=-1), "'files.values.json' must be"),
        (lambda m: m.update(timing_files=["nope.txt"]), "names 'nope.txt'"),
        (lambda m: m.update(failures=[{"index": 1}]), "'failures' lists 1 items"),
    ],
)
def test_manifest_fields_are_checked_against_the_files(toy, tmp_path, change, message):
    """Even a manifest whose id was recomputed after the edit is refused."""
    rep = run_stage(spec(toy, tmp_path, set={"reject_every": 3}))[0]
    edit_manifest(rep.path, change, fix_id=True)
    with pytest.raises(ArtifactError, match=message):
        artifacts.verify_shard(rep.path)


def test_verify_refuses_a_gathered_output_of_other_shards(toy, tmp_path):
    run_stage(spec(toy, tmp_path, set={"num_shards": 2}))
    run_stage(spec(toy, tmp_path, set={"num_shards": 2, "seed": 3}, shard=1))
    with pytest.raises(ArtifactError, match="gathered/manifest.json: gathered from other shards"):
        artifacts.verify_tree(tmp_path / "toy_numbers")


def test_a_failed_gather_leaves_no_stale_gathered_output(toy, tmp_path, monkeypatch):
    from tests.pipeline.toy_stages import ToyNumbers

    run_stage(spec(toy, tmp_path, set={"num_shards": 2}))
    for k in (0, 1):  # per-shard reruns (a DVC matrix) leave the old gathered output behind
        run_stage(spec(toy, tmp_path, set={"num_shards": 2, "seed": 3}, shard=k))
    assert (tmp_path / "toy_numbers" / "gathered").exists()

    def failing_gather(*args, **kwargs):
        raise ValueError("x")

    monkeypatch.setattr(ToyNumbers, "gather", failing_gather)
    with pytest.raises(Exception, match="toy_numbers gather: x"):
        gather_stage(spec(toy, tmp_path, set={"num_shards": 2, "seed": 3}))
    assert not (tmp_path / "toy_numbers" / "gathered").exists()
