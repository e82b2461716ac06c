"""Spread over training seeds: the mean and spread of evaluation metrics of several runs.

The Wilson intervals of :mod:`.report` are rollout noise only; a model trained with another
``train.seed`` moves the rates by more. :func:`seed_spread` takes one evaluation per training
seed (the same evaluate params, :class:`~stages.evaluate.reader.Evaluation`) and reports, per
method, the mean, sample standard deviation, min and max over the seeds of the overall
success rate, friction A and B, every object's rate and the completion time per distance bin.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from stages.evaluate.reader import Evaluation
from stages.evaluate.report import aggregate

__all__ = ["seed_spread", "spread_markdown"]

MIN_SEEDS = 3


def _stats(values: Sequence[float | None]) -> dict[str, Any]:
    vals = [float(v) for v in values if v is not None]
    if not vals:
        return {"n": 0, "mean": None, "std": None, "min": None, "max": None}
    return {
        "n": len(vals),
        "mean": float(np.mean(vals)),
        "std": float(np.std(vals, ddof=1)) if len(vals) > 1 else None,
        "min": min(vals),
        "max": max(vals),
    }


def seed_spread(runs: Mapping[str, Evaluation], min_seeds: int = MIN_SEEDS) -> dict[str, Any]:
    """Mean and spread over the runs (label -> evaluation, one per training seed).

    Raises:
        ValueError: fewer than ``min_seeds`` runs, or runs of different grids (methods, bins,
            split), which are not the same measurement.
    """
    if len(runs) < min_seeds:
        raise ValueError(f"{len(runs)} evaluations given; the spread needs >= {min_seeds} seeds")
    grids = {
        (tuple(e.methods), tuple(e.yaw_bins), tuple(e.distance_bins), e.split)
        for e in runs.values()
    }
    if len(grids) != 1:
        raise ValueError(
            f"the evaluations differ in methods, bins or split ({sorted(runs)}); "
            "only runs of the same evaluate params can be pooled"
        )
    one = next(iter(runs.values()))
    per = {
        k: aggregate(e.records, e.methods, e.yaw_bins, e.distance_bins)["methods"]
        for k, e in runs.items()
    }
    out: dict[str, Any] = {"seeds": sorted(runs), "split": one.split, "methods": {}}
    for m in one.methods:
        ms = [per[k][m] for k in sorted(runs)]
        objects = list(dict.fromkeys(o for v in ms for o in v["objects"]))
        dist = list(ms[0]["distance"])
        out["methods"][m] = {
            "success_rate": _stats([v["success_rate"] for v in ms]),
            "success_rate_A": _stats([v["success_rate_A"] for v in ms]),
            "success_rate_B": _stats([v["success_rate_B"] for v in ms]),
            "objects": {
                o: _stats([v["objects"].get(o, {}).get("success_rate") for v in ms])
                for o in objects
            },
            "completion_time_s": {
                d: _stats([v["distance"][d]["completion_time_s"] for v in ms]) for d in dist
            },
        }
    return out


def _cell(s: Mapping[str, Any], scale: float = 100.0, digits: int = 0) -> str:
    if s["mean"] is None:
        return "-"
    sd = "" if s["std"] is None else f" ± {scale * s['std']:.{digits}f}"
    return f"{scale * s['mean']:.{digits}f}{sd} (n={s['n']})"


def spread_markdown(spread: Mapping[str, Any]) -> str:
    """The spread as markdown: success [%] and per-object success, mean ± sd over seeds."""
    methods = spread["methods"]
    first = next(iter(methods.values()))
    objs, dist = list(first["objects"]), list(first["completion_time_s"])
    head = ["Method", "Avg", "Fric. A", "Fric. B", *objs, *[f"time {d} [s]" for d in dist]]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for m, v in methods.items():
        row = [
            m,
            _cell(v["success_rate"]),
            _cell(v["success_rate_A"]),
            _cell(v["success_rate_B"]),
            *[_cell(v["objects"][o]) for o in objs],
            *[_cell(v["completion_time_s"][d], 1.0, 2) for d in dist],
        ]
        lines.append("| " + " | ".join(row) + " |")
    lines += [
        "",
        f"Mean ± sample standard deviation over the training seeds {', '.join(spread['seeds'])}"
        f" ({spread['split']} objects); n: seeds with a value. Success in [%].",
    ]
    return "\n".join(lines) + "\n"
