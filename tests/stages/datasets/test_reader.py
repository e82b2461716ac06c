"""The zero-copy reader: every feature round-trips, several roots read as one dataset."""

import json

import numpy as np
import pytest

from stages.datasets import DatasetError, EpisodeDataset, Feature, write_episodes

FEATS = {
    "a": Feature("float32", (5, 33, 4)),
    "b": Feature("float64", (3,)),
    "c": Feature("uint8", (5,)),
    "d": Feature("float32", ()),
}


def _write(root, lengths, seed, ids):
    rng = np.random.default_rng(seed)
    n = sum(lengths)
    frames = {k: rng.uniform(0, 200, size=(n, *f.shape)).astype(f.dtype) for k, f in FEATS.items()}
    meta = {"episode_id": ids, "object_id": [f"o{i}" for i in ids]}
    tasks = [f"push o{i}" for i in ids]
    write_episodes(root, FEATS, frames, lengths, meta, fps=10.0, tasks=tasks)
    return frames


def test_loader_round_trips_every_feature(tmp_path):
    lengths = [3, 1, 4]
    frames = _write(tmp_path, lengths, 0, [5, 9, 2])
    ds = EpisodeDataset([tmp_path])
    assert set(ds.features) == set(FEATS)  # LeRobot's own columns are not features
    for k in FEATS:
        got = ds.frames(k)
        np.testing.assert_array_equal(got, frames[k])
        assert got.dtype == np.dtype(FEATS[k].dtype)
    assert not ds.frames("a").flags.owndata  # a view of the Arrow buffer
    assert ds.frames("d").shape == (8,)
    assert list(ds.episode_ends) == [3, 4, 8]
    assert [len(e["a"]) for e in ds] == lengths
    np.testing.assert_array_equal(ds.episode(2)["b"], frames["b"][4:])
    assert list(ds.frames("episode_index")) == [0, 0, 0, 1, 2, 2, 2, 2]
    assert list(ds.frames("frame_index")) == [0, 1, 2, 0, 0, 1, 2, 3]
    meta = ds.episodes()
    assert list(meta["episode_id"]) == [5, 9, 2] and list(meta["object_id"]) == ["o5", "o9", "o2"]
    assert not any(k.startswith("stats/") for k in meta)


def test_several_roots_count_on_as_one_dataset(tmp_path):
    f1 = _write(tmp_path / "s0", [2, 3], 1, [0, 1])
    f2 = _write(tmp_path / "s1", [4], 2, [7])
    ds = EpisodeDataset([tmp_path / "s0", tmp_path / "s1"])
    assert (ds.num_episodes, ds.num_frames) == (3, 9)
    np.testing.assert_array_equal(ds.frames("a"), np.concatenate([f1["a"], f2["a"]]))
    assert list(ds.frames("index")) == list(range(9))
    assert list(ds.frames("episode_index")) == [0, 0, 1, 1, 1, 2, 2, 2, 2]
    meta = ds.episodes()
    assert list(meta["episode_index"]) == [0, 1, 2]
    assert list(meta["dataset_from_index"]) == [0, 2, 5]
    assert list(meta["dataset_to_index"]) == [2, 5, 9]
    assert list(meta["episode_id"]) == [0, 1, 7]


def test_old_or_foreign_layouts_are_refused(tmp_path):
    _write(tmp_path, [2], 0, [0])
    info = json.loads((tmp_path / "meta/info.json").read_text())
    (tmp_path / "meta/info.json").write_text(json.dumps({**info, "codebase_version": "v2.1"}))
    with pytest.raises(DatasetError, match="codebase version 'v2.1' is not 'v3.0'"):
        EpisodeDataset([tmp_path])
    with pytest.raises(DatasetError, match="unknown feature 'e'"):
        (tmp_path / "meta/info.json").write_text(json.dumps(info))
        EpisodeDataset([tmp_path]).frames("e")
