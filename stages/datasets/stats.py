"""Feature statistics as LeRobot v3.0 keeps them (``meta/stats.json``, ``stats/*`` episode rows).

LeRobot reduces a numeric feature over every axis but the last: a ``(N, D)`` vector feature gets
``(D,)`` statistics, a ``(N, A, B, C)`` feature ``(C,)`` statistics (one per channel, as for
images), and a per-frame scalar ``(1,)``. ``count`` is the number of frames, shape ``(1,)``.
Quantiles are exact here (``np.quantile``, linear); LeRobot's writer approximates them with
histograms, and its dataset quantiles are count-weighted means of the episodes' quantiles.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

__all__ = ["QUANTILES", "STAT_KEYS", "feature_stats", "stats_to_json"]

QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
QUANTILE_KEYS = tuple(f"q{round(q * 100):02d}" for q in QUANTILES)
STAT_KEYS = ("min", "max", "mean", "std", "count", *QUANTILE_KEYS)


def feature_stats(values: np.ndarray) -> dict[str, np.ndarray]:
    """Statistics of one feature's frames.

    Args:
        values: (N,) for per-frame scalars, (N, *shape) otherwise; N >= 1.

    Returns:
        ``STAT_KEYS`` -> float64 arrays of shape (shape[-1],) (or (1,) for scalars); ``count``
        is int64 (1,).
    """
    arr = np.asarray(values)
    n = len(arr)
    if n == 0:
        raise ValueError("statistics need at least one frame")
    channels = arr.reshape(-1, 1) if arr.ndim == 1 else arr.reshape(-1, arr.shape[-1])
    channels = channels.astype(np.float64, copy=False)
    out = {
        "min": channels.min(axis=0),
        "max": channels.max(axis=0),
        "mean": channels.mean(axis=0),
        "std": channels.std(axis=0),
        "count": np.array([n], dtype=np.int64),
    }
    for key, q in zip(QUANTILE_KEYS, np.quantile(channels, QUANTILES, axis=0), strict=True):
        out[key] = q
    return out


def stats_to_json(stats: Mapping[str, Mapping[str, np.ndarray]]) -> dict[str, dict[str, list]]:
    """``{feature: {stat: array}}`` as JSON-ready nested lists."""
    return {k: {s: np.asarray(v).tolist() for s, v in st.items()} for k, st in stats.items()}
