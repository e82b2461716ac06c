"""The decompose stage through the framework: artifacts, sharding, cache, bad input."""

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import stages.decompose.stage  # noqa: F401  (registers the stage)
from pipeline import artifacts
from pipeline.runner import RunSpec, run_stage
from stages.decompose.reader import held_out_ids, object_dirs
from tests.settings import fast

REPO = Path(__file__).resolve().parents[3]
CHEAP = ["can_small", "box", "ball"]


def run(data, **section):
    section.setdefault("objects", CHEAP)
    spec = RunSpec("decompose", fast({"decompose": section}), data, REPO)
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

    def objects(files):  # every object file, props.json included (no wall-clock data)
        return {k: v for k, v in files.items() if k.startswith("objects/")}

    assert objects(files_two) == objects(files_one) and len(objects(files_one)) >= 12
    # A forced rebuild restores every object from the content cache.
    (forced,) = run_stage(
        RunSpec(
            "decompose", fast({"decompose": {"objects": CHEAP}}), tmp_path / "one", REPO, force=True
        )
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


FLAT = "v 0 0 0\nv 0.05 0 0\nv 0 0.05 0\nv 0.05 0.05 0\nf 1 2 3\nf 2 4 3\n"
COLLINEAR = "v 0 0 0\nv 0.02 0 0\nv 0.04 0 0\nf 1 2 3\n"


def events_of(shard):
    return [json.loads(x) for x in (shard / artifacts.EVENTS).read_text().splitlines()]


def test_bad_meshes_are_rejected_and_the_good_object_is_published(tmp_path):
    ycb = tmp_path / "ycb"
    make_ycb(ycb, "001_good", CUBE)
    make_ycb(ycb, "002_empty", "")
    make_ycb(ycb, "003_collinear", COLLINEAR)
    make_ycb(ycb, "004_flat", FLAT)
    (rep,) = run(tmp_path / "data", source="ycb", ycb_root=str(ycb), objects=[])
    manifest = artifacts.verify_shard(rep.path)
    assert sorted(object_dirs([rep.path])) == ["001_good"]
    assert (rep.path / "objects" / "001_good" / "object.xml").is_file()
    assert sorted(p.name for p in (rep.path / "objects").iterdir()) == ["001_good"]
    assert manifest["counts"] == {"items": 4, "objects": 1, "failed": 3, "rejected": 3}
    assert manifest["rejected_by_reason"] == {"empty_mesh": 1, "degenerate_mesh": 2}
    failed = manifest["summary"]["failed"]
    assert sorted(failed) == ["002_empty", "003_collinear", "004_flat"]
    expect = {
        "002_empty": "002_empty/google_16k/textured.obj: mesh file is empty",
        "003_collinear": "003_collinear/google_16k/textured.obj: all faces are degenerate",
        "004_flat": "004_flat/google_16k/textured.obj: zero filled volume",
    }
    for object_id, text in expect.items():
        assert failed[object_id].startswith(text) and "\n" not in failed[object_id]
        assert str(tmp_path) not in failed[object_id]  # no absolute path in the summary
    rejected = {e["key"]: e for e in events_of(rep.path) if e["event"] == "rejected"}
    assert {k: e["reason"] for k, e in rejected.items()} == {
        "002_empty": "empty_mesh",
        "003_collinear": "degenerate_mesh",
        "004_flat": "degenerate_mesh",
    }
    assert rejected["004_flat"]["error"] == failed["004_flat"]


@pytest.mark.parametrize(
    "text, message",
    [
        ("", "empty"),
        ("this is not a mesh\n", ""),
        ("v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n", "degenerate"),
        (CUBE.replace("0.05", "50"), "millimetres"),
        (CUBE.replace("v 0 0 0", "v nan 0 0"), "nan"),
    ],
)
def test_each_kind_of_bad_mesh_is_a_one_line_rejection(tmp_path, text, message):
    # issue 25: one bad mesh is a rejection naming it; the other objects are published
    ycb = tmp_path / "ycb"
    make_ycb(ycb, "001_good", CUBE)
    make_ycb(ycb, "002_bad", text)
    data = tmp_path / "data"
    (rep,) = run(data, source="ycb", ycb_root=str(ycb), objects=[])
    failed = rep.manifest["summary"]["failed"]
    assert list(failed) == ["002_bad"]
    assert message in failed["002_bad"].lower() and "\n" not in failed["002_bad"]
    assert rep.manifest["counts"]["objects"] == 1
    assert sorted(object_dirs([rep.path])) == ["001_good"]
    assert not list((data / "decompose").glob(".tmp-*"))


@pytest.mark.slow
def test_cli_bad_mesh_is_a_rejection_not_a_crash(tmp_path):
    ycb = tmp_path / "ycb"
    make_ycb(ycb, "002_bad", "")
    out = cli(tmp_path, "--set", "decompose.source=ycb", "--set", f"decompose.ycb_root={ycb}")
    assert out.returncode == 0 and "Traceback" not in out.stderr, out.stderr
    (shard,) = (tmp_path / "d" / "decompose").glob("shard-*")
    manifest = artifacts.verify_shard(shard)
    assert manifest["summary"]["failed"] == {  # (params.yaml adds a 1.25x variant)
        "002_bad": "002_bad/google_16k/textured.obj: mesh file is empty",
        "002_bad_x125": "002_bad_x125: 002_bad/google_16k/textured.obj: mesh file is empty",
    }


def cli(tmp_path, *args):
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.run(
        [
            sys.executable,
            "-m",
            "pipeline.stage",
            "decompose",
            "--data",
            str(tmp_path / "d"),
            "--workers",
            "1",
            *args,
        ],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )


@pytest.mark.parametrize(
    ("sets", "needle"),
    [
        pytest.param(  # (run as a subprocess: slow)
            ["decompose.objects=[001_cube, 009_nope]"],
            "decompose.objects: unknown YCB id '009_nope'; the 2 valid ids: 001_cube, 002_box",
            marks=pytest.mark.slow,
        ),
        (["decompose.ycb_root={root}/missing"], "missing does not exist"),
        (["decompose.ycb_root={root}/empty"], "no scans found (expected <id>_<name>/"),
        (["decompose.ycb_root="], "decompose.ycb_root must be set when decompose.source='ycb'"),
        (
            ["decompose.source=procedural", "decompose.objects=[teapot]"],
            "unknown catalog id 'teapot'; the 12 valid ids: can_large, can_small, box, book, mug",
        ),
    ],
    ids=["unknown_ycb_id", "missing_root", "empty_root", "unset_root", "unknown_procedural_id"],
)
def test_cli_bad_selection_is_one_line_exit_2(tmp_path, sets, needle, capsys, monkeypatch):
    """The CLI entry point in process (python -m pipeline.stage runs exactly main(argv));
    one case also as a subprocess, to see no traceback escapes the interpreter."""
    from pipeline.stage import main

    root = tmp_path / "ycb"
    make_ycb(root, "001_cube", CUBE)
    make_ycb(root, "002_box", CUBE)
    (root / "empty").mkdir()
    args = ["--set", "decompose.source=ycb", "--set", f"decompose.ycb_root={root}"]
    for s in sets:
        args += ["--set", s.format(root=root)]
    if "009_nope" in sets[0]:
        out = cli(tmp_path, *args)
        code, stderr = out.returncode, out.stderr
    else:
        monkeypatch.chdir(REPO)
        code = main(["decompose", "--data", str(tmp_path / "d"), "--workers", "1", *args])
        stderr = capsys.readouterr().err
    lines = stderr.strip().splitlines()
    assert code == 2, stderr
    assert len(lines) == 1 and lines[0].startswith("error: ") and needle in lines[0], lines
    assert not (tmp_path / "d" / "decompose").exists()


def test_artifact_ids_do_not_depend_on_clock_or_directory(tmp_path):
    def content(rep):
        return {k: v for k, v in rep.manifest["files"].items() if k != artifacts.EVENTS}

    roots = {}
    for where in ("a/b", "c"):
        roots[where] = tmp_path / where / "ycb"
        make_ycb(roots[where], "001_cube", CUBE)
    (proc_a,) = run(tmp_path / "a/b/proc", objects=["box"])
    (proc_c,) = run(tmp_path / "c/proc", objects=["box"])
    (ycb_a,) = run(tmp_path / "a/b/data", source="ycb", ycb_root=str(roots["a/b"]), objects=[])
    (ycb_ac,) = run(tmp_path / "c/data", source="ycb", ycb_root=str(roots["a/b"]), objects=[])
    (ycb_c,) = run(tmp_path / "c/data2", source="ycb", ycb_root=str(roots["c"]), objects=[])
    for a, b in ((proc_a, proc_c), (ycb_a, ycb_ac)):  # same params, other data directory
        assert a.manifest["artifact_id"] == b.manifest["artifact_id"]
        assert content(a) == content(b) and a.manifest["summary"] == b.manifest["summary"]
    # the same scan under another root: the same files (no absolute path in them); only the
    # ycb_root param differs
    assert (
        content(ycb_c) == content(ycb_a) and ycb_c.manifest["summary"] == ycb_a.manifest["summary"]
    )
    for rep in (proc_a, ycb_a):
        props = json.loads(next((rep.path / "objects").glob("*/props.json")).read_text())
        assert not {"seconds", "timings"} & set(props) and len(props["source_sha256"]) == 64
        assert "seconds" not in json.dumps(rep.manifest["summary"])
        assert str(tmp_path) not in (rep.path / "objects.json").read_text()
        # the timings are in the events log (not part of the artifact id)
        (item,) = [e for e in events_of(rep.path) if e["event"] == "item"]
        assert item["decompose_seconds"] > 0 and item["timings"]["coacd"] >= 0


def test_mesh_edited_in_place_is_recomputed(tmp_path):
    ycb = tmp_path / "ycb"
    make_ycb(ycb, "001_cube", CUBE)
    data = tmp_path / "data"
    (first,) = run(data, source="ycb", ycb_root=str(ycb), objects=[])
    (again,) = run(data, source="ycb", ycb_root=str(ycb), objects=[])
    assert again.skipped and again.manifest["artifact_id"] == first.manifest["artifact_id"]
    mesh = ycb / "001_cube" / "google_16k" / "textured.obj"
    mesh.write_text(CUBE.replace("0.05", "0.06"))  # same size on disk would not matter
    (edited,) = run(data, source="ycb", ycb_root=str(ycb), objects=[])
    assert not edited.skipped
    assert edited.manifest["artifact_id"] != first.manifest["artifact_id"]
    props = json.loads((edited.path / "objects" / "001_cube" / "props.json").read_text())
    assert props["source_sha256"] == hashlib.sha256(mesh.read_bytes()).hexdigest()
    assert props["extents"] == pytest.approx([0.06, 0.06, 0.06])
    (events,) = [e for e in events_of(edited.path) if e["event"] == "item"]
    assert events["cached"] is False  # the content cache keys on the mesh's content too
    (settled,) = run(data, source="ycb", ycb_root=str(ycb), objects=[])
    assert settled.skipped
