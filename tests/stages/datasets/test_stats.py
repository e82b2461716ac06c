"""Feature statistics follow LeRobot's reduction (over every axis but the last)."""

import numpy as np
import pytest

from stages.datasets.stats import STAT_KEYS, feature_stats


def test_vector_and_multi_axis_features_reduce_to_their_last_axis():
    rng = np.random.default_rng(3)
    x = rng.normal(size=(50, 2, 5, 4)).astype(np.float32)
    s = feature_stats(x)
    assert set(s) == set(STAT_KEYS) and s["count"].tolist() == [50]
    channels = x.reshape(-1, 4).astype(np.float64)
    np.testing.assert_allclose(s["mean"], channels.mean(0))
    np.testing.assert_allclose(s["std"], channels.std(0))
    np.testing.assert_allclose(s["q50"], np.median(channels, 0))
    assert s["min"].shape == s["q99"].shape == (4,)
    assert (s["q01"] <= s["q10"]).all() and (s["q90"] <= s["q99"]).all()


def test_scalars_and_single_frames():
    s = feature_stats(np.array([1, 3, 8], dtype=np.uint8))
    assert s["max"].tolist() == [8.0] and s["mean"].tolist() == [4.0]
    one = feature_stats(np.array([[2.0, 5.0]]))
    assert one["q10"].tolist() == one["mean"].tolist() == [2.0, 5.0] and one["std"].tolist() == [
        0,
        0,
    ]
    with pytest.raises(ValueError, match="at least one frame"):
        feature_stats(np.zeros((0, 3)))
