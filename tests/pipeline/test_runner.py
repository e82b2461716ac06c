import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pipeline import artifacts
from pipeline.config import load_params
from pipeline.errors import ArtifactError, InputError, UsageError
from pipeline.executors import LocalExecutor, SerialExecutor
from pipeline.runner import RunSpec, run_stage, shard_range

REPO = Path(__file__).resolve().parents[2]


def spec(params, data, **kw):
    sections = load_params(params)
    for key, value in kw.pop("set", {}).items():
        sections.setdefault("toy_numbers", {})[key] = value
    return RunSpec(
        stage=kw.pop("stage", "toy_numbers"),
        sections=sections,
        data_root=data,
        repo_root=REPO,
        **kw,
    )


def all_values(data):
    out = {}
    for d in sorted((data / "toy_numbers").glob("shard-*")):
        artifacts.verify_shard(d)
        out.update(json.loads((d / "values.json").read_text()))
    return out


def test_shard_range_partitions():
    for n in (0, 1, 7, 100):
        for shards in (1, 3, 8):
            got = [i for k in range(shards) for i in range(*shard_range(n, k, shards))]
            assert got == list(range(n))


def test_union_of_shards_equals_one_shard_and_workers_do_not_matter(toy, tmp_path):
    run_stage(spec(toy, tmp_path / "one"))
    run_stage(spec(toy, tmp_path / "three", set={"num_shards": 3}))
    with LocalExecutor(2) as ex:
        run_stage(spec(toy, tmp_path / "workers", set={"num_shards": 3}), ex)
    one = all_values(tmp_path / "one")
    assert len(one) == 10 and len(set(one.values())) == 10
    assert one == all_values(tmp_path / "three") == all_values(tmp_path / "workers")


def test_rerun_skips_verified_shards_and_force_recomputes(toy, tmp_path):
    first = run_stage(spec(toy, tmp_path))[0]
    assert not first.skipped
    again = run_stage(spec(toy, tmp_path))[0]
    assert again.skipped and again.manifest["artifact_id"] == first.manifest["artifact_id"]
    forced = run_stage(spec(toy, tmp_path, force=True))[0]
    assert not forced.skipped
    assert forced.manifest["artifact_id"] == first.manifest["artifact_id"]  # deterministic
    changed = run_stage(spec(toy, tmp_path, set={"seed": 1}))[0]
    assert not changed.skipped
    assert changed.manifest["artifact_id"] != first.manifest["artifact_id"]


def test_tampered_shard_is_recomputed(toy, tmp_path):
    first = run_stage(spec(toy, tmp_path))[0]
    (first.path / "values.json").write_text("{}")
    again = run_stage(spec(toy, tmp_path))[0]
    assert not again.skipped
    assert artifacts.verify_shard(again.path)["artifact_id"] == first.manifest["artifact_id"]


def test_rejections_are_counted_by_reason(toy, tmp_path):
    rep = run_stage(spec(toy, tmp_path, set={"reject_every": 3}))[0]
    assert rep.manifest["rejected_by_reason"] == {"divisible": 4}
    assert rep.manifest["counts"]["accepted"] == 6
    events = [json.loads(x) for x in (rep.path / "events.jsonl").read_text().splitlines()]
    assert [e["event"] for e in events].count("rejected") == 4
    assert events[0]["event"] == "start" and events[-1]["event"] == "end"


def test_all_items_failing_leaves_nothing_and_keeps_old_output(toy, tmp_path):
    good = run_stage(spec(toy, tmp_path))[0]
    with pytest.raises(InputError, match="all 10 items failed.*item-0: bad input on purpose"):
        run_stage(spec(toy, tmp_path, set={"fail_on": -2}, force=True))
    assert artifacts.verify_shard(good.path)["artifact_id"] == good.manifest["artifact_id"]
    assert not [p for p in (tmp_path / "toy_numbers").iterdir() if p.name.startswith(".tmp")]


def test_shard_out_of_range_and_unknown_stage(toy, tmp_path):
    with pytest.raises(UsageError, match=r"shard 5 is out of range; valid shards .*0\.\.2"):
        run_stage(spec(toy, tmp_path, set={"num_shards": 3}, shard=5))
    with pytest.raises(UsageError, match="unknown stage 'nope'; valid stages: .*toy_numbers"):
        run_stage(spec(toy, tmp_path, stage="nope"))
    assert not (tmp_path / "toy_numbers").exists()


def test_downstream_verifies_upstream(toy, tmp_path):
    with pytest.raises(ArtifactError, match="toy_numbers/shard-00000: upstream artifact missing"):
        run_stage(spec(toy, tmp_path, stage="toy_total"))
    run_stage(spec(toy, tmp_path, set={"num_shards": 2}))
    rep = run_stage(spec(toy, tmp_path, stage="toy_total", set={"num_shards": 2}))[0]
    total = json.loads((rep.path / "total.json").read_text())["total"]
    assert total == pytest.approx(sum(all_values(tmp_path).values()))
    assert [u["shard"] for u in rep.manifest["upstream"]] == [0, 1]
    (tmp_path / "toy_numbers" / "shard-00001" / "values.json").write_text("{}")
    with pytest.raises(ArtifactError, match="shard-00001/values.json: size"):
        run_stage(spec(toy, tmp_path, stage="toy_total", set={"num_shards": 2}))
    # params changed upstream since it ran: refused as stale
    with pytest.raises(ArtifactError, match="other parameters"):
        run_stage(spec(toy, tmp_path, stage="toy_total", set={"num_shards": 2, "seed": 9}))


def test_metrics_written_after_full_run(toy, tmp_path):
    run_stage(spec(toy, tmp_path, set={"num_shards": 2}, metrics_dir=tmp_path / "metrics"))
    metrics = json.loads((tmp_path / "metrics" / "toy_numbers.json").read_text())
    assert metrics["counts"]["accepted"] == 10
    assert metrics["sum"] == pytest.approx(sum(all_values(tmp_path).values()))


def test_serial_and_pool_executors_keep_order():
    items = list(range(20))
    assert list(SerialExecutor().map(abs, items)) == items
    with LocalExecutor(2) as ex:
        assert list(ex.map(abs, items)) == items


@pytest.mark.slow
def test_kill_mid_shard_leaves_nothing_partial_and_rerun_completes(toy, tmp_path):
    data = tmp_path / "data"
    env = {**os.environ, "DEXFORGE_STAGES": "tests.pipeline.toy_stages", "PYTHONPATH": str(REPO)}
    cmd = [
        sys.executable,
        "-m",
        "pipeline.stage",
        "toy_numbers",
        "--params",
        str(toy),
        "--data",
        str(data),
        "--workers",
        "2",
        "--set",
        "toy_numbers.sleep=0.3",
    ]
    proc = subprocess.Popen(cmd, cwd=REPO, env=env, start_new_session=True, stderr=subprocess.PIPE)
    deadline = time.time() + 60
    while time.time() < deadline:
        tmps = list((data / "toy_numbers").glob(".tmp-*/items/*.txt")) if data.exists() else []
        if len(tmps) >= 2:
            break
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not list((data / "toy_numbers").glob("shard-*"))
    rerun = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=120)
    assert rerun.returncode == 0, rerun.stderr
    assert not list((data / "toy_numbers").glob(".tmp-*"))
    assert len(all_values(data)) == 10


def test_gather_writes_a_verified_stage_level_artifact(toy, tmp_path):
    from pipeline.runner import gather_stage

    run_stage(spec(toy, tmp_path, set={"num_shards": 3}))
    gathered = tmp_path / "toy_numbers" / "gathered"
    m = artifacts.verify_shard(gathered)
    assert m["kind"] == "gather" and m["summary"] == {"n": 10}
    assert json.loads((gathered / "all_values.json").read_text()) == all_values(tmp_path)
    assert [u["shard"] for u in m["upstream"]] == [0, 1, 2]
    assert len(artifacts.verify_tree(tmp_path / "toy_numbers")) == 3
    # a shard rerun alone (e.g. a DVC matrix entry) leaves the gathered output stale: refused
    run_stage(spec(toy, tmp_path, set={"num_shards": 3, "mode": "normal"}, shard=1))
    run_stage(spec(toy, tmp_path, set={"num_shards": 3, "mode": "normal"}, shard=0))
    run_stage(spec(toy, tmp_path, set={"num_shards": 3, "mode": "normal"}, shard=2))
    sec = {"num_shards": 3, "mode": "normal"}
    with pytest.raises(ArtifactError, match="gathered from other shards"):
        run_stage(spec(toy, tmp_path, stage="toy_total", set=sec))
    gather_stage(spec(toy, tmp_path, set=sec))
    run_stage(spec(toy, tmp_path, stage="toy_total", set=sec))
    (gathered / "all_values.json").write_text("{}")
    with pytest.raises(ArtifactError, match="all_values.json"):
        artifacts.verify_tree(tmp_path / "toy_numbers")


def test_code_change_of_the_stage_recomputes_instead_of_skipping(toy, tmp_path, monkeypatch):
    from tests.pipeline import toy_stages

    first = run_stage(spec(toy, tmp_path))[0]
    code = first.manifest["code_version"]["stage_code"]
    assert code
    # workers see the same code version (caches a stage keeps across runs key on it)
    assert (first.path / "items" / "item-0.code").read_text() == code
    assert run_stage(spec(toy, tmp_path))[0].skipped
    real = artifacts.source_hash
    monkeypatch.setattr(
        artifacts, "source_hash", lambda roots, assets=(): "edited" + real(roots, assets)[:10]
    )
    again = run_stage(spec(toy, tmp_path))[0]
    assert not again.skipped
    assert toy_stages.ToyNumbers.code_dirs(REPO)[0] == Path(toy_stages.__file__).parent
