"""Concurrent publishers of one shard (pipeline.locks)."""

import os
import subprocess
import sys
import time
from pathlib import Path

from pipeline import artifacts
from tests.pipeline.test_runner import all_values

REPO = Path(__file__).resolve().parents[2]

PUBLISHER = """
import sys
from pathlib import Path
from pipeline import artifacts
from pipeline.locks import shard_lock
data, tag, locked = Path(sys.argv[1]), sys.argv[2], sys.argv[3] == "1"
root = data / "s"
for i in range(150):
    tmp = artifacts.new_temp_dir(root, "shard-00000")
    (tmp / "v.txt").write_text(f"{tag}-{i}")
    artifacts.write_manifest(tmp, stage="s", shard={"index": 0, "count": 1}, params_hash="p",
                             upstream=[], counts={})
    if locked:
        with shard_lock(data, "s", "shard-00000"):
            artifacts.publish_dir(tmp, root / "shard-00000")
    else:
        artifacts.publish_dir(tmp, root / "shard-00000")
"""


def publishers(data, locked):
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", PUBLISHER, str(data), tag, locked],
            cwd=REPO,
            env=env,
            stderr=subprocess.PIPE,
            text=True,
        )
        for tag in ("a", "b")
    ]
    return [(p.wait(timeout=120), p.stderr.read()) for p in procs]


def test_two_processes_publishing_one_shard_under_the_lock_never_crash(tmp_path):
    results = publishers(tmp_path, "1")
    assert [rc for rc, _ in results] == [0, 0], results
    m = artifacts.verify_shard(tmp_path / "s" / "shard-00000")
    assert (tmp_path / "s" / "shard-00000" / "v.txt").read_text() in ("a-149", "b-149")
    assert m["files"]["v.txt"]["size"] == 5
    assert not list((tmp_path / "s").glob(".tmp-*"))


def test_a_second_run_of_a_shard_waits_for_the_first_and_finds_it_up_to_date(toy, tmp_path):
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
        "1",
        "--set",
        "toy_numbers.sleep=0.1",
    ]
    first = subprocess.Popen(cmd, cwd=REPO, env=env, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 60
    while not list((data / "toy_numbers").glob(".tmp-shard-*")) and time.time() < deadline:
        time.sleep(0.02)  # the first run holds the shard's lock once its temp dir exists
    second = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=120)
    assert first.wait(timeout=120) == 0, first.stderr.read()
    assert second.returncode == 0, second.stderr
    assert "waiting for its lock" in second.stderr and "up to date" in second.stderr
    assert len(all_values(data)) == 10
