"""The decompose stage through the framework: artifacts, sharding, cache, bad input."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import stages.decompose.stage  # noqa: F401  (registers the stage)
from pipeline import artifacts
from pipeline.runner import RunSpec, run_stage
from stages.decompose.stage import held_out_ids, object_dirs

REPO = Path(__file__).resolve().parents[3]
CHEAP = ["can_small", "box", "ball"]


def run(data, **section):
    section.setdefault("objects", CHEAP)
    spec = RunSpec("decompose", {"decompose": section}, data, REPO)
    return run_stage(spec)


def test_objects_become_verified_artifacts_with_compiling_mjcf(tmp_path):
    import mujoco

    (rep,) = run(tmp_path)
    manifest = artifacts.verify_shard(rep.path)
    assert manifest["counts"]["objects"] == 3
    dirs = object_dirs([rep.path])
    assert sorted(dirs) == sorted(CHEAP)
    for object_id, d in dirs.items():
        model = mujoco.MjModel.from_xml_path(str(d / "object.xml"))
        props = json.loads((d / "props.json").read_text())
        assert props["hull_count"] >= 1 and props["mass"] > 0
        assert model.body("object").mass[0] == pytest.approx(props["mass"], rel=1e-6)
        assert f"objects/{object_id}/props.json" in manifest["files"]


def test_scaled_variants_are_objects_and_held_out_with_their_base(tmp_path):
    reports = run(tmp_path, objects=["can_small", "ball"], scales=[1.2], num_shards=2)
    shards = [r.path for r in reports]
    assert sorted(object_dirs(shards)) == ["ball", "ball_x120", "can_small", "can_small_x120"]
    assert held_out_ids(["can_small"], shards) == ("can_small", "can_small_x120")
    assert held_out_ids([], shards) == ()


def test_shards_union_equals_single_run_and_cache_is_used(tmp_path):
    (one,) = run(tmp_path / "one")
    reports = run(tmp_path / "two", num_shards=2)
    files_one = artifacts.verify_shard(one.path)["files"]
    files_two = {}
    for r in reports:
        files_two.update(r.manifest["files"])

    def geometry(files):  # props.json also carries wall-clock seconds: compared separately
        return {
            k: v
            for k, v in files.items()
            if k.startswith("objects/") and not k.endswith("props.json")
        }

    assert geometry(files_two) == geometry(files_one) and len(geometry(files_one)) >= 9
    dirs_one = object_dirs([one.path])
    dirs_two = object_dirs([r.path for r in reports])
    for object_id in CHEAP:
        props = [
            json.loads((d[object_id] / "props.json").read_text()) for d in (dirs_one, dirs_two)
        ]
        for p in props:
            p.pop("seconds", None), p.pop("timings", None)
        assert props[0] == props[1]
    # A forced rebuild restores every object from the content cache.
    (forced,) = run_stage(
        RunSpec("decompose", {"decompose": {"objects": CHEAP}}, tmp_path / "one", REPO, force=True)
    )
    events = [json.loads(x) for x in (forced.path / "events.jsonl").read_text().splitlines()]
    assert [e["cached"] for e in events if e["event"] == "item"] == [True, True, True]
    assert forced.manifest["artifact_id"] == one.manifest["artifact_id"]


def make_ycb(root, name, text):
    d = root / name / "google_16k"
    d.mkdir(parents=True)
    (d / "textured.obj").write_text(text)


CUBE = "".join(f"v {x} {y} {z}\n" for x in (0, 0.05) for y in (0, 0.05) for z in (0, 0.05)) + (
    "f 1 3 4 2\nf 5 6 8 7\nf 1 2 6 5\nf 3 7 8 4\nf 1 5 7 3\nf 2 4 8 6\n"
)


@pytest.mark.parametrize(
    "text, message",
    [
        ("", "empty"),
        ("this is not a mesh\n", "no"),
        ("v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n", ""),
        (CUBE.replace("0.05", "50"), "millimetres"),
        (CUBE.replace("v 0 0 0", "v nan 0 0"), "NaN"),
    ],
)
def test_bad_mesh_is_rejected_and_the_good_object_published(tmp_path, text, message):
    # issue 25: one bad mesh is a rejection naming it; the other objects are published
    ycb = tmp_path / "ycb"
    make_ycb(ycb, "001_good", CUBE)
    make_ycb(ycb, "002_bad", text)
    data = tmp_path / "data"
    (rep,) = run(data, source="ycb", ycb_root=str(ycb), objects=[])
    (failure,) = rep.manifest["failures"]
    assert "002_bad" in failure["reason"] and message.lower() in failure["reason"].lower()
    assert "\n" not in failure["reason"]
    assert rep.manifest["counts"]["objects"] == 1
    assert sorted(object_dirs([rep.path])) == ["001_good"]
    assert not list((data / "decompose").glob(".tmp-*"))


def test_cli_bad_mesh_exit_code_and_one_line(tmp_path):
    ycb = tmp_path / "ycb"
    make_ycb(ycb, "002_bad", "")
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "pipeline.stage",
            "decompose",
            "--data",
            str(tmp_path / "d"),
            "--workers",
            "1",
            "--set",
            "decompose.source=ycb",
            "--set",
            f"decompose.ycb_root={ycb}",
        ],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 1
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "002_bad" in lines[0]
    assert not list((tmp_path / "d").glob("decompose/shard-*"))
