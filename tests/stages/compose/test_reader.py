"""The compose artifact's reader: what composite loads, and its one-line errors."""

from __future__ import annotations

import pytest

from stages.compose.ppo import PPOParams, train
from stages.compose.ppo_log import write_curves
from stages.compose.reader import (
    ComposeArtifactError,
    ResidualCheckpointError,
    load_fullres,
    load_residual_of,
    load_task_b_residual,
    residual_curves,
    residual_dirs,
    residual_name,
)
from stages.compose.residual import MODEL_FILE, save_residual
from tests.stages.compose.tiny_env import TargetEnv

PARAMS = PPOParams(num_envs=4, num_steps_per_env=4, iterations=1, checkpoint_every=1)


@pytest.fixture(scope="module")
def artifact(tmp_path_factory):
    """Two shards: a FullRes. residual in the first, a Task-B, another FullRes. and a -Finger
    residual in the second."""
    root = tmp_path_factory.mktemp("compose")
    run = train(lambda: TargetEnv(4), PARAMS, 0, root / "run")
    layout = {
        "shard-00000": [("fullres__GraspBall__OpenDoor", 3, 2)],
        "shard-00001": [
            ("task_b__GraspBall__OpenDoor", 3, 2),
            ("fullres__GraspBall__PushButton", 3, 2),
            ("task_b_nofinger__GraspBall__OpenDoor", 3, 2),
        ],
    }
    for shard, names in layout.items():
        for name, o, a in names:
            d = root / shard / "residuals" / name
            save_residual(d, run.actor_state, PARAMS, o, a, {"name": name})
            write_curves(run.rows, d)
    return [root / s for s in layout]


def test_each_kind_loads_from_whichever_shard_holds_it(artifact):
    assert load_fullres(artifact, "GraspBall", "PushButton").meta["name"].endswith("PushButton")
    assert load_task_b_residual(artifact, "GraspBall", "OpenDoor").meta["name"].startswith("task_b")
    assert load_fullres(artifact, "GraspBall", "OpenDoor").meta["name"].startswith("fullres")
    nf = load_task_b_residual(artifact, "GraspBall", "OpenDoor", nofinger=True)
    assert nf.meta["name"] == "task_b_nofinger__GraspBall__OpenDoor"
    assert len(residual_dirs(artifact)) == 4
    assert len(residual_curves(artifact, "fullres__GraspBall__OpenDoor")) == 1


def test_missing_residual_names_what_the_artifact_has(artifact):
    with pytest.raises(ComposeArtifactError) as e:
        load_task_b_residual(artifact, "PourMug", "OpenDoor")
    msg = str(e.value)
    assert "task_b__PourMug__OpenDoor" in msg and "task_b__GraspBall__OpenDoor" in msg
    assert "\n" not in msg
    with pytest.raises(ComposeArtifactError, match="has no residual 'task_b_nofinger__PickCan"):
        load_task_b_residual(artifact, "PickCan", "OpenDoor", nofinger=True)


@pytest.mark.parametrize(
    "args, words",
    [
        (("bogus", "GraspBall"), "unknown residual kind 'bogus'"),
        (("stabilizer", "GraspBall", "OpenDoor"), "takes no Task B"),
        (("task_b", "GraspBall"), "takes a Task B"),
    ],
)
def test_bad_names(args, words):
    with pytest.raises(ComposeArtifactError, match=words):
        residual_name(*args)


def test_corrupt_residual_is_one_line(artifact, tmp_path):
    import shutil

    shard = tmp_path / "shard-00000"
    shutil.copytree(artifact[0], shard)
    model = shard / "residuals" / "fullres__GraspBall__OpenDoor" / MODEL_FILE
    model.write_bytes(b"PK\x03\x04junk")
    with pytest.raises(ResidualCheckpointError) as e:
        load_residual_of([shard], "fullres", "GraspBall", "OpenDoor")
    assert "unreadable" in str(e.value) and "\n" not in str(e.value)
