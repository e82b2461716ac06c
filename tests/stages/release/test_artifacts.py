"""held_states and release as real runs on tiny settings: a moved data root, stale gathers,
the external choice file's base (issue 25 #3, #5, #7)."""

import json
import os
import shutil
from pathlib import Path

import mujoco
import numpy as np
import pytest

import stages.contacts.stage  # noqa: F401  (registers the stages)
import stages.decompose.stage  # noqa: F401
import stages.held_states.stage  # noqa: F401
import stages.release.stage  # noqa: F401
from pipeline import artifacts
from pipeline.errors import ArtifactError, DexforgeError
from pipeline.gather import gather_stage
from pipeline.runner import RunSpec, run_stage
from stages.held.states import FingerprintMismatch, load_library, mismatch_message, save_library
from stages.held_states.reader import LIBRARY_DIR
from stages.release.stage import HELD_STAGES

REPO = Path(__file__).resolve().parents[3]

TINY = {
    "decompose": {"objects": ["ball"], "scales": []},
    "contacts": {"modes": ["push"], "push_samples": 2},
    "held_states": {
        "skills": ["GraspBall"],
        "grasp_source": "ik_seed",
        "max_attempts": 2,
        "mcap_samples": 1,
    },
    "release": {
        "held_source": "ik",  # the held_states library (held_policy needs trained policies)
        "skills": ["GraspBall"],
        "task_b": ["OpenDoor", "PushButton"],
        "trials_per_mask": 1,
        "mcap_samples": 1,
        "trial": {"horizon_seconds": 0.1, "settle_seconds": 0.05},
    },
}
STAGES = ("decompose", "contacts", "held_states", "release")


def _run(name, root, sections=TINY, **kw):
    return run_stage(RunSpec(name, sections, root, REPO, **kw))


def _ids(root: Path) -> dict[str, str]:
    out = {}
    for name in ("held_states", "release"):
        for d in sorted((root / name).iterdir()):
            if (d / artifacts.MANIFEST).is_file():
                out[f"{name}/{d.name}"] = artifacts.read_manifest(d)["artifact_id"]
    return out


@pytest.fixture(scope="module")
def data_a(tmp_path_factory):
    root = tmp_path_factory.mktemp("a") / "data"
    for name in STAGES:
        _run(name, root)
    return root


@pytest.mark.slow
def test_a_moved_data_root_stays_up_to_date_and_reruns_to_the_same_ids(data_a, tmp_path):
    """Issue 25 #3: the fingerprint held absolute mesh paths, so release died after a move."""
    before = _ids(data_a)
    assert set(before) == {"held_states/shard-00000", "release/shard-00000", "release/gathered"}
    moved = tmp_path / "somewhere" / "else" / "with a longer name" / "data"
    shutil.copytree(data_a.parent, moved.parent)
    for name in ("held_states", "release"):
        (rep,) = _run(name, moved)
        assert rep.skipped, f"{name} recomputed after the move"
    assert _ids(moved) == before
    # recomputed in the new place, every file is the same: no path or clock in the content
    for name in ("held_states", "release"):
        (rep,) = _run(name, moved, force=True)
        assert not rep.skipped
    assert _ids(moved) == before


def test_a_state_from_another_model_is_a_one_line_error_naming_what_differs(data_a, tmp_path):
    root = tmp_path / "data"
    shutil.copytree(data_a, root)
    path = root / "held_states" / "shard-00000" / LIBRARY_DIR / "GraspBall.npz"
    lib = load_library(path)
    parts = json.loads(lib.parts)
    assert {"mesh", "geom", "body", "opt"} <= set(parts)
    parts["mesh"] = "0" * 16
    save_library(path, lib._replace(fingerprint="f" * 64, parts=json.dumps(parts)))
    artifacts.write_manifest(path.parents[1], **_fields(path.parents[1]))  # keeps it verifying
    with pytest.raises(FingerprintMismatch) as err:
        _run("release", root, force=True)
    msg = str(err.value)
    assert isinstance(err.value, DexforgeError) and "\n" not in msg
    assert "GraspBall" in msg and "differs in: mesh" in msg and "geom" not in msg
    assert "held_states --force" in msg


def _fields(shard: Path) -> dict:
    m = artifacts.read_manifest(shard)
    return {k: v for k, v in m.items() if k not in ("schema_version", "files", "artifact_id")}


def test_stale_gathered_is_refused_and_a_failed_gather_leaves_none(data_a, tmp_path, monkeypatch):
    """Issue 25 #5 (gather) and #7: a relative choices_file resolves against the repo root."""
    root = tmp_path / "data"
    shutil.copytree(data_a, root)
    choice = tmp_path / "choices" / "release.json"
    choice.parent.mkdir()
    good = {"GraspBall/OpenDoor": "00111", "GraspBall/PushButton": "01110"}
    choice.write_text(json.dumps(good))
    external = {
        **TINY,
        "release": {
            **TINY["release"],
            "seed": 1,
            "selector": {"kind": "external", "choices_file": os.path.relpath(choice, REPO)},
        },
    }
    elsewhere = tmp_path / "cwd"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)  # the relative path must not resolve against the cwd
    # new trials, no gather: the old gathered/ belongs to the old trials
    _run("release", root, external, shard=0)
    with pytest.raises(ArtifactError, match="gathered from other shards"):
        artifacts.verify_tree(root / "release")
    choice.write_text(json.dumps({**good, "GraspBall/OpenDoor": "11111"}))
    with pytest.raises(DexforgeError, match="releases 0 finger"):
        gather_stage(RunSpec("release", external, root, REPO))
    assert not (root / "release" / "gathered").exists()
    assert not [p for p in (root / "release").iterdir() if p.name.startswith(".")]
    choice.write_text(json.dumps(good))
    gathered = gather_stage(RunSpec("release", external, root, REPO))
    artifacts.verify_tree(root / "release")
    for pair, mask in good.items():
        doc = json.loads((gathered / "masks" / pair.replace("/", "__") / "mask.json").read_text())
        assert doc["mask"] == mask and doc["selector"] == "external"
        assert np.sum(doc["task_b_action_mask"][6:]) > 0


def test_the_mismatch_names_the_stage_that_wrote_the_library():
    """release.held_source policy: the library to rebuild is held_policy's, not held_states'."""
    model = mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><geom size='0.1'/></worldbody></mujoco>"
    )
    assert HELD_STAGES == {"ik": "held_states", "policy": "held_policy"}
    for stage in HELD_STAGES.values():
        msg = mismatch_message("PickCan", "", model, stage)
        assert f"`python -m pipeline.stage {stage} --force`" in msg and "\n" not in msg
