"""The evaluate artifact as other code reads it: its rollout records and grid settings.

Each evaluate shard's manifest summary holds its rollout records (every field of
``rollouts.csv``, typed) with the methods and bin edges; :func:`evaluation_records` gathers
them over an artifact's shards, the way the stage's own metrics do.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

__all__ = ["Evaluation", "evaluation_records"]


class Evaluation(NamedTuple):
    """One evaluate artifact's rollouts and its grid."""

    records: list[dict[str, Any]]
    methods: list[str]
    yaw_bins: list[float]
    distance_bins: list[float]
    split: str | None


def evaluation_records(shard_dirs: Sequence[Path]) -> Evaluation:
    """The rollouts of an evaluate artifact's shards (``data/evaluate/shard-*``), in shard
    order.

    Raises:
        FileNotFoundError: a shard without a manifest (not a published evaluate shard).
    """
    records: list[dict[str, Any]] = []
    first: dict[str, Any] = {}
    for d in shard_dirs:
        path = Path(d) / "manifest.json"
        if not path.is_file():
            raise FileNotFoundError(f"{d}: no manifest.json; not a published evaluate shard")
        summary = json.loads(path.read_text()).get("summary", {})
        first = first or summary
        records.extend(summary.get("records", []))
    return Evaluation(
        records,
        list(first.get("methods", [])),
        list(first.get("yaw_bins", [])),
        list(first.get("distance_bins", [])),
        first.get("split"),
    )
