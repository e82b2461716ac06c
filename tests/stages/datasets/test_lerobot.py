"""The writer's layout meets LeRobot v3.0's contract; the contract check fails on violations."""

import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from stages.datasets import DatasetError, Feature, write_episodes
from tests.stages.datasets.lerobot_layout import layout_problems


def _write(root, **overrides):
    rng = np.random.default_rng(1)
    feats = {
        "observation.state": Feature("float32", (3,), ("x", "y", "z")),
        "observation.tactile": Feature("float32", (2, 5, 4)),
        "observation.contact": Feature("uint8", (2,), ("thumb", "index")),
        "reward": Feature("float64", ()),
    }
    lengths = [3, 1, 4]
    frames = {k: rng.uniform(0, 9, size=(8, *f.shape)).astype(f.dtype) for k, f in feats.items()}
    kwargs = dict(
        root=root,
        features=feats,
        frames=frames,
        episode_lengths=lengths,
        episodes={"episode_id": [50, 90, 20], "object_id": ["a", "b", "a"]},
        fps=10.0,
        tasks=["push a", "push b", "push a"],
        robot_type="dexforge_hand",
        extra_info={"stage": "test"},
    )
    kwargs.update(overrides)
    return write_episodes(**kwargs), frames


def test_written_dataset_meets_the_v30_layout(tmp_path):
    info, _ = _write(tmp_path)
    assert layout_problems(tmp_path) == []
    assert info["robot_type"] == "dexforge_hand" and info["stage"] == "test"
    assert info["total_tasks"] == 2 and info["features"]["reward"]["shape"] == [1]
    eps = pq.read_table(tmp_path / "meta/episodes/chunk-000/file-000.parquet").to_pydict()
    assert eps["episode_id"] == [50, 90, 20] and eps["tasks"] == [
        ["push a"],
        ["push b"],
        ["push a"],
    ]
    # per-episode stats of episode 2 are those of its own 4 frames
    data = pq.read_table(tmp_path / "data/chunk-000/file-000.parquet").to_pydict()
    assert eps["stats/reward/max"][2] == [pytest.approx(max(data["reward"][4:]))]
    assert data["task_index"] == [0, 0, 0, 1, 0, 0, 0, 0]


def _rewrite(path, **columns):
    table = pq.read_table(path)
    for name, values in columns.items():
        i = table.column_names.index(name)
        table = table.set_column(i, name, pa.array(values, table.schema.field(name).type))
    pq.write_table(table, path)


CORRUPTIONS = {
    "index is not 0..N-1": lambda r: _rewrite(r / "data/chunk-000/file-000.parquet", index=[1] * 8),
    "frame_index does not restart": lambda r: _rewrite(
        r / "data/chunk-000/file-000.parquet", frame_index=list(range(8))
    ),
    "names a task its episode": lambda r: _rewrite(
        r / "data/chunk-000/file-000.parquet", task_index=[0, 0, 0, 0, 0, 0, 0, 1]
    ),
    "not contiguous": lambda r: _rewrite(
        r / "meta/episodes/chunk-000/file-000.parquet", dataset_to_index=[3, 5, 8]
    ),
    "info.json lacks ['chunks_size']": lambda r: (r / "meta/info.json").write_text(
        json.dumps(
            {
                k: v
                for k, v in json.loads((r / "meta/info.json").read_text()).items()
                if k != "chunks_size"
            }
        )
    ),
    "stats of observation.tactile": lambda r: (r / "meta/stats.json").write_text(
        json.dumps(
            {
                **json.loads((r / "meta/stats.json").read_text()),
                "observation.tactile": {"mean": [0.0] * 4},
            }
        )
    ),
}


@pytest.mark.parametrize("what", sorted(CORRUPTIONS))
def test_the_layout_check_catches_violations(tmp_path, what):
    _write(tmp_path)
    CORRUPTIONS[what](tmp_path)
    problems = layout_problems(tmp_path)
    assert any(what in p for p in problems), problems


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        ({"fps": 12.5}, "fps must be a positive whole number"),
        ({"tasks": ["push a"]}, "1 tasks given for 3 episodes"),
        ({"tasks": ["push a", "", "push a"]}, "non-empty task string"),
        ({"episodes": {"episode_index": [1, 2, 3]}}, "reserved by LeRobot"),
        ({"extra_info": {"fps": 3}}, "info.json keys that LeRobot defines"),
        ({"episode_lengths": [3, 0, 5]}, "at least one frame"),
    ],
)
def test_bad_input_is_rejected_before_anything_is_written(tmp_path, overrides, match):
    with pytest.raises(DatasetError, match=match):
        _write(tmp_path / "ds", **overrides)
    assert not (tmp_path / "ds").exists()
