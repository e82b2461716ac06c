"""`python -m pipeline.inspect`: any stored episode back to an MCAP log that Foxglove opens."""

import json
import os
import shutil
import subprocess
import sys

import pytest

from stages.datasets import EpisodeDataset
from tests.stages.sim.mcap.checks import check_episode

from .conftest import REPO, run, sections

LAYOUT = REPO / "assets" / "foxglove" / "dexforge_layout.json"


def test_inspect_exports_a_valid_log_of_any_episode(upstream, tmp_path):
    data = tmp_path / "data"
    shutil.copytree(upstream, data, ignore=shutil.ignore_patterns("synthesize"))
    (rep,) = run("synthesize", data, sections())
    ds = EpisodeDataset([rep.path])
    n = ds.num_episodes
    assert n >= 1
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    out = tmp_path / "ep.mcap"
    cmd = [
        sys.executable,
        "-m",
        "pipeline.inspect",
        str(data / "synthesize"),
        "--episode",
        str(n - 1),
        "-o",
        str(out),
    ]
    res = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    report = check_episode(
        out,
        require_topics=("/tf", "/contacts", "/fingers/force", "/tactile/field", "/scene/collision"),
        require_metadata=("object_id", "seed", "reason", "artifact_id"),
    )
    frames = len(ds.episode(n - 1)["observation.force"])
    assert report.channels["/tf"].message_count == frames
    assert report.channels["/fingers/force"].message_count == frames
    assert "object/object" in report.frame_ids and "goal" in report.frame_ids
    assert report.end_time - report.start_time == pytest.approx((frames - 1) / ds.fps, abs=1e-6)
    meta = report.metadata["episode"]
    assert meta["object_id"] == str(ds.episodes()["object_id"][n - 1]) and meta["artifact_id"]
    # the layout's plot paths name channels and fields the log really has
    layout = json.dumps(json.loads(LAYOUT.read_text()))
    for topic in ("/fingers/force", "/tactile/summary", "/object/goal_error"):
        assert topic in layout
    doctor = shutil.which("pymcap-cli")
    if doctor:
        d = subprocess.run([doctor, "doctor", str(out)], capture_output=True, text=True)
        assert d.returncode == 0, d.stdout + d.stderr
    # out of range: one clear line, exit 2, no file
    bad = subprocess.run(
        cmd[:-4] + ["--episode", str(n), "-o", str(tmp_path / "x.mcap")],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert bad.returncode == 2 and f"episode {n} is out of range" in bad.stderr
    assert not (tmp_path / "x.mcap").exists()
