import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


def cli(*args, params=None, data=None):
    env = {**os.environ, "DEXFORGE_STAGES": "tests.pipeline.toy_stages", "PYTHONPATH": str(REPO)}
    cmd = [sys.executable, "-m", "pipeline.stage", *args]
    if params:
        cmd += ["--params", str(params)]
    if data:
        cmd += ["--data", str(data), "--workers", "1"]
    return subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=120)


def test_list_prints_graph():
    out = cli("--list")
    assert out.returncode == 0
    assert "toy_numbers" in out.stdout and "reads: toy_numbers" in out.stdout


@pytest.mark.parametrize(
    "args, message",
    [
        (["nope"], "error: unknown stage 'nope'; valid stages: toy_numbers, toy_total"),
        (["toy_numbers", "--shard", "3"], "error: shard 3 is out of range; valid shards"),
        (["toy_numbers", "--set", "toy_numbers.n_item=3"], "unknown key 'toy_numbers.n_item'"),
        (["toy_numbers", "--set", "toy_numbers.n_items=x"], "toy_numbers.n_items: expected an int"),
        (["toy_numbers", "--set", "other.a=1"], "unknown section 'other'"),
        (
            ["toy_numbers", "--profile", "huge"],
            "unknown profile 'huge'; valid profiles: default, full",
        ),
    ],
)
def test_usage_errors_exit_2_one_line_nothing_written(toy, tmp_path, args, message):
    data = tmp_path / "data"
    out = cli(*args, params=toy, data=data)
    assert out.returncode == 2, out.stderr
    assert message in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1
    assert not data.exists()


def test_run_verify_and_bad_input(toy, tmp_path):
    data = tmp_path / "data"
    ok = cli("toy_numbers", "--profile", "full", params=toy, data=data)
    assert ok.returncode == 0, ok.stderr
    ver = cli("--verify", str(data / "toy_numbers"))
    assert ver.returncode == 0 and ver.stdout.startswith("ok toy_numbers shard 0/1")
    (data / "toy_numbers" / "shard-00000" / "values.json").write_text("{}")
    bad = cli("--verify", str(data / "toy_numbers"))
    assert bad.returncode == 1 and "values.json" in bad.stderr
    # every item failing is a systematic error: exit 1, one line, nothing published
    fail = cli(
        "toy_numbers",
        "--set",
        "toy_numbers.fail_on=-2",
        "--force",
        params=toy,
        data=tmp_path / "d2",
    )
    assert fail.returncode == 1 and "all 10 items failed" in fail.stderr
    assert "Traceback" not in fail.stderr
    assert not list((tmp_path / "d2" / "toy_numbers").glob("shard-*"))
