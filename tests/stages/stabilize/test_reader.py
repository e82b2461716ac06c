"""The stabilize artifact's reader: what compose and composite load, and its one-line errors."""

from __future__ import annotations

import pytest

from stages.compose.ppo import PPOParams, train
from stages.compose.residual import MODEL_FILE, ResidualCheckpointError, save_residual
from stages.stabilize.reader import (
    StabilizeArtifactError,
    load_stabilizer,
    stabilizer_dir,
    stabilizer_dirs,
    stabilizer_summary,
)
from tests.stages.compose.tiny_env import TargetEnv

PARAMS = PPOParams(num_envs=4, num_steps_per_env=4, iterations=1, checkpoint_every=1)


@pytest.fixture(scope="module")
def artifact(tmp_path_factory):
    """Two shards: GraspBall's stabilizer in the first, PickCan's and its -Finger one in the
    second."""
    root = tmp_path_factory.mktemp("stabilize")
    run = train(lambda: TargetEnv(4), PARAMS, 0, root / "run")
    layout = {
        "shard-00000": ["stabilizer__GraspBall"],
        "shard-00001": ["stabilizer__PickCan", "stabilizer_nofinger__PickCan"],
    }
    for shard, names in layout.items():
        for name in names:
            d = root / shard / "residuals" / name
            save_residual(d, run.actor_state, PARAMS, 3, 2, {"name": name})
            (d / "summary.json").write_text('{"env_steps": 16}\n')
    return [root / s for s in layout]


def test_each_stabilizer_loads_from_whichever_shard_holds_it(artifact):
    assert load_stabilizer(artifact, "GraspBall").meta["name"] == "stabilizer__GraspBall"
    nf = load_stabilizer(artifact, "PickCan", nofinger=True)
    assert nf.meta["name"] == "stabilizer_nofinger__PickCan" and nf.act_dim == 2
    assert stabilizer_dir(artifact, "PickCan") == artifact[1] / "residuals" / "stabilizer__PickCan"
    assert len(stabilizer_dirs(artifact)) == 3
    assert stabilizer_summary(artifact, "GraspBall") == {"env_steps": 16}


def test_a_missing_stabilizer_is_named_in_one_line(artifact):
    with pytest.raises(StabilizeArtifactError) as e:
        load_stabilizer(artifact, "PourMug")
    msg = str(e.value)
    assert "no stabilizer 'stabilizer__PourMug'" in msg and "stabilizer__GraspBall" in msg
    assert "\n" not in msg
    with pytest.raises(StabilizeArtifactError, match="'stabilizer_nofinger__GraspBall'"):
        stabilizer_dir(artifact, "GraspBall", nofinger=True)
    with pytest.raises(StabilizeArtifactError, match="it has: none"):
        stabilizer_dir([], "GraspBall")


def test_a_corrupt_stabilizer_is_one_line(artifact, tmp_path):
    import shutil

    shard = tmp_path / "shard-00000"
    shutil.copytree(artifact[0], shard)
    (shard / "residuals" / "stabilizer__GraspBall" / MODEL_FILE).write_bytes(b"PK\x03\x04junk")
    with pytest.raises(ResidualCheckpointError) as e:
        load_stabilizer([shard], "GraspBall")
    assert "unreadable" in str(e.value) and "\n" not in str(e.value)
