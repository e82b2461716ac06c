"""The composite evaluation's numbers: success S_A*S_B per pair and row, intervals, failure modes.

A rollout record (one per composite rollout, from the compose runtime) carries ``pair``
(``"<TaskA>/<TaskB>"``), ``method``, ``init_ok`` (Task A succeeded), ``transition_ok`` (the
object survived the hand-over), ``retained_throughout`` (the object stayed retained from Task
A's success to the episode's end) and ``task_b_success``. Composite success is computed here,
never taken from the record: S_A * S_B with S_A = ``init_ok and retained_throughout`` and S_B
= ``task_b_success``, so a rollout that finishes Task B after dropping the object fails, and so
does one that keeps the object but never finishes Task B.

A rollout's failure mode is the first stage that failed, in execution order: ``init_fail``
(Task A never succeeded), ``transition_fail`` (the object was lost in the transition),
``dropped_during_b`` (lost during concurrent execution), ``b_fail`` (retained, Task B not done).

Intervals are Wilson 95 % intervals of the rollouts (the primitives stage's helper,
:func:`stages.primitives.reader.wilson`): sampling noise only. The row's average is the mean of
the per-pair rates (the paper's "average composite success"); its interval is the Wilson
interval of the pooled counts when every pair has the same number of rollouts (then the pooled
rate is that mean), else a normal interval of the stratified mean.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from stages.primitives.reader import wilson

__all__ = [
    "FAILURE_MODES",
    "aggregate",
    "composite_success",
    "failure_mode",
    "mean_over_pairs",
    "rate_cell",
]

FAILURE_MODES = ("init_fail", "transition_fail", "dropped_during_b", "b_fail")
"""The paper's four failure modes, in execution order."""


def composite_success(r: Mapping[str, Any]) -> bool:
    """S_A * S_B of one rollout: Task A succeeded and its object stayed retained throughout,
    and Task B was done."""
    s_a = bool(r["init_ok"]) and bool(r["retained_throughout"])
    return s_a and bool(r["task_b_success"])


def failure_mode(r: Mapping[str, Any]) -> str:
    """The first stage that failed (:data:`FAILURE_MODES`), '' for a composite success."""
    if not r["init_ok"]:
        return "init_fail"
    if not r["transition_ok"]:
        return "transition_fail"
    if not r["retained_throughout"]:
        return "dropped_during_b"
    if not r["task_b_success"]:
        return "b_fail"
    return ""


def _round(x: float | None, digits: int = 4) -> float | None:
    return None if x is None else round(float(x), digits)


def rate_cell(successes: int, n: int) -> dict[str, Any]:
    """A success rate with its Wilson 95 % interval (rate None for n = 0)."""
    lo, hi = wilson(successes, n)
    return {
        "rollouts": int(n),
        "successes": int(successes),
        "success_rate": _round(successes / n) if n else None,
        "ci95": [_round(lo), _round(hi)] if n else None,
    }


def mean_over_pairs(cells: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """The mean of per-pair rates with a 95 % interval (see the module docstring).

    Args:
        cells: one :func:`rate_cell` per pair (pairs without rollouts are left out).
    """
    cells = [c for c in cells if c["rollouts"]]
    if not cells:
        return {"pairs": 0, "rollouts": 0, "success_rate": None, "ci95": None}
    ns = np.array([c["rollouts"] for c in cells], dtype=np.float64)
    ks = np.array([c["successes"] for c in cells], dtype=np.float64)
    p = ks / ns
    mean = float(p.mean())
    if np.all(ns == ns[0]):
        lo, hi = wilson(int(ks.sum()), int(ns.sum()))
    else:
        half = 1.96 * float(np.sqrt(np.sum(p * (1 - p) / ns))) / len(p)
        lo, hi = max(0.0, mean - half), min(1.0, mean + half)
    return {
        "pairs": len(cells),
        "rollouts": int(ns.sum()),
        "success_rate": _round(mean),
        "ci95": [_round(lo), _round(hi)],
    }


def _modes(rs: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    counts = {m: 0 for m in FAILURE_MODES}
    for r in rs:
        mode = failure_mode(r)
        if mode:
            counts[mode] += 1
    n = len(rs)
    return {
        "counts": counts,
        "fractions": {m: _round(c / n) if n else None for m, c in counts.items()},
    }


def touches(rs: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """What the held object touched besides the hand after Task A was held, over the rollouts
    that got that far (``init_ok``): the fractions that touched the fixture and the table, and
    of the drops during Task B the fraction that had touched the fixture by then."""
    held = [r for r in rs if r["init_ok"]]
    drops = [r for r in held if failure_mode(r) == "dropped_during_b"]

    def frac(xs: Sequence[Mapping[str, Any]], what: str) -> float | None:
        hits = sum(what in str(r.get("object_touched", "")).split("+") for r in xs)
        return _round(hits / len(xs)) if xs else None

    return {
        "held": len(held),
        "fixture": frac(held, "fixture"),
        "table": frac(held, "table"),
        "drops": len(drops),
        "drops_touching_fixture": frac(drops, "fixture"),
    }


def aggregate(
    records: Sequence[Mapping[str, Any]], methods: Sequence[str], pairs: Sequence[str]
) -> dict[str, Any]:
    """Per row: composite success per pair and averaged over pairs, S_A and S_B alone (for the
    record), the failure-mode tally, what the held object touched (:func:`touches`).

    Args:
        records: rollout records (see the module docstring).
        methods: the rows, in table order.
        pairs: the pairs, in table order (the average is over these).
    """
    out: dict[str, Any] = {}
    for m in methods:
        mine = [r for r in records if r["method"] == m]
        per_pair: dict[str, Any] = {}
        for p in pairs:
            rs = [r for r in mine if r["pair"] == p]
            cell = rate_cell(sum(composite_success(r) for r in rs), len(rs))
            a = sum(bool(r["init_ok"]) and bool(r["retained_throughout"]) for r in rs)
            b = sum(bool(r["task_b_success"]) for r in rs)
            cell["s_a"] = _round(a / len(rs)) if rs else None
            cell["s_b"] = _round(b / len(rs)) if rs else None
            cell["failures"] = _modes(rs)["counts"]
            per_pair[p] = cell
        out[m] = {
            "mean": mean_over_pairs(list(per_pair.values())),
            "pairs": per_pair,
            "failures": _modes(mine),
            "touches": touches(mine),
        }
    return out
