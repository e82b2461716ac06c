"""MuJoCo Menagerie's Shadow Hand (18 actuators on 22 joints, J1 + J2 of four fingers through one
tendon each) through contacts, synthesize, held_states and release on one object, small counts.
Skipped when ../shared/hands/menagerie_shadow_hand is absent."""

from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

import stages.release.stage  # noqa: F401  (registers the stages)
import stages.synthesize.stage  # noqa: F401
from pipeline.artifacts import read_manifest
from pipeline.runner import RunSpec, run_stage
from stages.contacts.table import read_contacts, read_meta, to_numpy
from tests.settings import fast
from tests.stages.shadow_hand import shadow_hand_dir

REPO = Path(__file__).resolve().parents[2]
FOLDER = shadow_hand_dir()

SECTIONS = {
    "decompose": {"objects": ["can_small"], "scales": []},
    "contacts": {
        "hand": "menagerie_shadow_right",
        "modes": ["push", "grasp"],
        "push_samples": 16,
        "grasp_samples": 16,
    },
    "synthesize": {"num_shards": 1, "configs_per_object": 4, "chunk_size": 2, "mcap_episodes": 0},
    "held_states": {
        "skills": ["PickCan"],
        "grasp_source": "ik_seed",
        "max_attempts": 4,
        "mcap_samples": 0,
    },
    "release": {
        "held_source": "ik",
        "skills": ["PickCan"],
        "task_b": ["OpenDoor", "PushButton"],
        "trials_per_mask": 1,
        "mcap_samples": 0,
        "trial": {"horizon_seconds": 0.1, "settle_seconds": 0.05},
    },
}


@pytest.mark.slow
@pytest.mark.skipif(FOLDER is None, reason="Menagerie Shadow Hand not found")
def test_menagerie_hand_runs_every_simulating_stage(tmp_path, monkeypatch):
    monkeypatch.setenv("DEXFORGE_SHARED", str(FOLDER.parents[1]))
    data = tmp_path / "data"
    for stage in ("decompose", "contacts", "synthesize", "held_states"):
        run_stage(RunSpec(stage, fast(SECTIONS), data, REPO))
    (held,) = sorted((data / "held_states").glob("shard-*"))
    # the spec's own can seeds (seeds.can in its hand.yaml) lift the can: 13/16 at 16 attempts
    assert read_manifest(held)["counts"]["states"] >= 1
    run_stage(RunSpec("release", fast(SECTIONS), data, REPO))
    (release,) = sorted((data / "release").glob("shard-*"))
    masks = {r["mask"] for r in pq.read_table(release / "trials.parquet").to_pylist()}
    assert len(masks) == 32  # every 2^5 finger mask tried on a Menagerie held state
    shards = sorted((data / "contacts").glob("shard-*"))
    meta, table = read_meta(shards[0]), read_contacts(shards)
    assert meta["n_action"] == 28 and meta["action_layout"][-1] == "rh_THJ1"
    assert table.num_rows > 0
    q = to_numpy(table, "hand_q")
    np.testing.assert_allclose(q[:, 6:], to_numpy(table, "finger_q"))  # the action is joint space
    for stage in ("synthesize", "held_states"):
        assert any((data / stage).glob("shard-*/manifest.json")), stage
