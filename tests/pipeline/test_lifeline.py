"""Pool workers die with their parent (pipeline.lifeline)."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

psutil = pytest.importorskip("psutil")

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_kill_9_of_a_pool_run_leaves_no_worker_and_no_resource_tracker(toy, tmp_path):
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
        "toy_numbers.sleep=2",
    ]
    proc = subprocess.Popen(cmd, cwd=REPO, env=env, stderr=subprocess.DEVNULL)
    parent = psutil.Process(proc.pid)
    deadline = time.time() + 60
    children = []
    while time.time() < deadline:  # two workers plus the resource tracker, all started
        children = parent.children(recursive=True)
        if len(children) >= 3 and sum("spawn_main" in " ".join(c.cmdline()) for c in children) >= 2:
            break
        time.sleep(0.05)
    assert len(children) >= 3, [c.cmdline() for c in children]
    time.sleep(0.3)  # the workers are in their items now
    os.kill(proc.pid, signal.SIGKILL)  # the parent only, as `kill -9 PID` does
    proc.wait()
    _, alive = psutil.wait_procs(children, timeout=5)
    for p in alive:  # don't leave them behind even when the test fails
        p.kill()
    assert not alive, [p.cmdline() for p in alive]
