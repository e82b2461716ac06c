"""Preservation ratios: how much of each primitive's standalone capability survives composition.

The seed (section 5) reports an A-side and a B-side ratio per method (Frozen ~0.10 / 0.49,
DexCompose ~0.81 / 0.89) without a formula; this harness defines them, per pair (A, B) and row:

- **A side** = P(Task A succeeded and its object stayed retained throughout the composite
  rollout) / S_A^alone, with S_A^alone the frozen Task-A policy's standalone success rate (the
  primitives stage's evaluation). About P(retained | Task A succeeded) when the composite's init
  phase succeeds as often as Task A does alone: the share of Task A's capability (achieve and
  keep the hold) that Task B's execution leaves intact.
- **B side** = P(Task B done | Task A succeeded) / S_B^alone, with S_B^alone the frozen Task-B
  policy's standalone success rate. Task B only starts after Task A's success, so an init
  failure counts against the A side alone; Task B counts as done whether or not the object
  stayed retained (dropping it is the A side's loss).

A row's ratio is the mean of its per-pair ratios. Ratios are not clipped: above 1 means the
composition does better than the primitive alone (e.g. a residual that helps Task B).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

__all__ = ["TARGETS", "PreservationError", "preservation"]

TARGETS = {"a": 0.81, "b": 0.89}
"""The issue's targets for the full method (the seed's DexCompose figures)."""


class PreservationError(ValueError):
    """A standalone rate is missing or zero (no ratio can be formed)."""


def _standalone(rates: Mapping[str, float], skill: str) -> float:
    if skill not in rates:
        raise PreservationError(
            f"no standalone success rate of skill {skill!r}; the primitives evaluation has "
            f"{sorted(rates)}"
        )
    rate = float(rates[skill])
    if rate <= 0.0:
        raise PreservationError(
            f"skill {skill!r} never succeeds alone (standalone success 0): no preservation ratio"
        )
    return rate


def _ratios(rs: Sequence[Mapping[str, Any]], s_a: float, s_b: float) -> dict[str, Any]:
    n = len(rs)
    started = [r for r in rs if r["init_ok"]]
    kept = sum(bool(r["retained_throughout"]) for r in started)
    done = sum(bool(r["task_b_success"]) for r in started)
    a = kept / n / s_a if n else None
    b = done / len(started) / s_b if started else None
    return {
        "a": None if a is None else round(a, 4),
        "b": None if b is None else round(b, 4),
        "retained": round(kept / n, 4) if n else None,
        "b_given_init": round(done / len(started), 4) if started else None,
    }


def _mean(values: Sequence[float | None]) -> float | None:
    vals = [v for v in values if v is not None]
    return round(float(np.mean(vals)), 4) if vals else None


def preservation(
    records: Sequence[Mapping[str, Any]],
    methods: Sequence[str],
    pairs: Sequence[str],
    standalone: Mapping[str, float],
) -> dict[str, Any]:
    """A-side and B-side ratios per row, per pair and averaged over the pairs.

    Args:
        records: rollout records (``pair``, ``method``, ``init_ok``, ``retained_throughout``,
            ``task_b_success``).
        methods: the rows.
        pairs: ``"<TaskA>/<TaskB>"`` names.
        standalone: skill -> its frozen policy's standalone success rate.

    Raises:
        PreservationError: a pair's skill without a (positive) standalone rate.
    """
    out: dict[str, Any] = {
        "standalone": {
            s: round(float(standalone[s]), 4)
            for s in dict.fromkeys(x for p in pairs for x in p.split("/"))
            if s in standalone
        }
    }
    rows: dict[str, Any] = {}
    for m in methods:
        per: dict[str, Any] = {}
        for p in pairs:
            task_a, task_b = p.split("/")
            s_a, s_b = _standalone(standalone, task_a), _standalone(standalone, task_b)
            per[p] = _ratios([r for r in records if r["method"] == m and r["pair"] == p], s_a, s_b)
        rows[m] = {
            "a": _mean([v["a"] for v in per.values()]),
            "b": _mean([v["b"] for v in per.values()]),
            "pairs": per,
        }
    out["methods"] = rows
    return out
