"""LeRobot-like episode storage: every feature round-trips, zero-copy reads."""

import json

import numpy as np

from stages.datasets import EpisodeDataset, Feature, write_episodes


def test_loader_round_trips_every_feature(tmp_path):
    rng = np.random.default_rng(0)
    feats = {
        "a": Feature("float32", (5, 33, 4)),
        "b": Feature("float64", (3,)),
        "c": Feature("uint8", (5,)),
        "d": Feature("float32", ()),
    }
    lengths = [3, 1, 4]
    frames = {k: rng.uniform(0, 200, size=(8, *f.shape)).astype(f.dtype) for k, f in feats.items()}
    write_episodes(
        tmp_path,
        feats,
        frames,
        lengths,
        {"episode_index": [5, 9, 2], "object_id": ["x", "y", "z"]},
        fps=10.0,
    )
    info = json.loads((tmp_path / "meta" / "info.json").read_text())
    assert info["total_frames"] == 8 and info["features"]["a"]["shape"] == [5, 33, 4]
    ds = EpisodeDataset([tmp_path])
    for k in feats:
        got = ds.frames(k)
        np.testing.assert_array_equal(got, frames[k])
        assert got.dtype == np.dtype(feats[k].dtype)
    assert not ds.frames("a").flags.owndata  # a view of the Arrow buffer
    assert list(ds.episode_ends) == [3, 4, 8]
    assert [len(e["a"]) for e in ds] == lengths
    np.testing.assert_array_equal(ds.episode(2)["b"], frames["b"][4:])
    assert list(ds.frames("episode_index")) == [5, 5, 5, 9, 2, 2, 2, 2]
