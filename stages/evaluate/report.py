"""Evaluation outputs: aggregated metrics, the paper-style markdown tables, plot rows.

The tables are the paper's three: success per yaw bin x friction, completion time per goal
distance bin, success per object (rows methods, columns objects). Every cell carries its
rollout count and a 95 % interval (Wilson for a rate, Student's t for a mean time).
"""

from __future__ import annotations

import csv
import io
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from scipy.special import stdtrit  # Student's t quantile (scipy.stats costs ~1 s to import)

__all__ = [
    "FRICTIONS",
    "aggregate",
    "bin_label",
    "mean_interval",
    "markdown_table",
    "plot_rows",
    "wilson_interval",
    "write_csv",
]

FRICTIONS = ("A", "B")


def bin_label(edges: Sequence[float], i: int) -> str:
    """``"0-30"`` for bin ``i`` of ``edges``."""
    return f"{edges[i]:g}-{edges[i + 1]:g}"


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float] | None:
    """Wilson score interval of a success rate (95 % at the default ``z``); None for n = 0.

    Only the rollouts' sampling noise: a model trained with another seed moves the rate by
    more than that (the closing notes of issue 8 measure it)."""
    if n <= 0:
        return None
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return float(max(centre - half, 0.0)), float(min(centre + half, 1.0))


def mean_interval(values: Sequence[float], level: float = 0.95) -> tuple[float, float] | None:
    """Student's t interval of the mean of ``values`` (95 % by default); None below 2 values."""
    n = len(values)
    if n < 2:
        return None
    m, sd = float(np.mean(values)), float(np.std(values, ddof=1))
    half = float(stdtrit(n - 1, 0.5 + level / 2)) * sd / np.sqrt(n)
    return m - half, m + half


def _ci(successes: int, n: int) -> list[float] | None:
    ci = wilson_interval(successes, n)
    return None if ci is None else [round(ci[0], 4), round(ci[1], 4)]


def _rate_cell(rs: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    ok = sum(bool(r["success"]) for r in rs)
    return {
        "episodes": len(rs),
        "successes": ok,
        "success_rate": _mean([float(r["success"]) for r in rs]),
        "success_ci95": _ci(ok, len(rs)),
    }


def _time_cell(rs: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    times = [float(r["completion_time"]) for r in rs if r["success"]]
    ci = mean_interval(times)
    return {
        **_rate_cell(rs),
        "completion_time_s": _mean(times),
        "completion_time_ci95": None if ci is None else [round(ci[0], 4), round(ci[1], 4)],
    }


def _mean(values: Sequence[float]) -> float | None:
    return float(np.mean(values)) if len(values) else None


def aggregate(
    records: Sequence[Mapping[str, Any]],
    methods: Sequence[str],
    edges: Sequence[float],
    distance_edges: Sequence[float] = (),
) -> dict[str, Any]:
    """Success rates per method and (yaw bin, friction) cell, per goal-distance bin and per
    object, averages, latency and targets.

    Args:
        records: one dict per rollout with ``method``, ``friction``, ``bin``, ``success``,
            ``completion_time``, ``position_error``, ``yaw_error``, ``plan_ms``, ``object_id``
            and (for the distance table) ``distance_bin``.
        methods: the methods in table order.
        edges: yaw-bin edges [deg].
        distance_edges: goal-distance bin edges [m] (empty: no distance table).
    """
    objects = list(dict.fromkeys(str(r["object_id"]) for r in records if "object_id" in r))
    out: dict[str, Any] = {"methods": {}}
    for m in methods:
        mine = [r for r in records if r["method"] == m]
        cells = {}
        for b in range(len(edges) - 1):
            for f in FRICTIONS:
                rs = [r for r in mine if r["bin"] == b and r["friction"] == f]
                ok = [r for r in rs if r["success"]]
                cells[f"{bin_label(edges, b)}/{f}"] = {
                    **_rate_cell(rs),
                    "completion_time_s": _mean([r["completion_time"] for r in ok]),
                    "position_error_m": _mean([r["position_error"] for r in rs]),
                    "yaw_error_deg": _mean([r["yaw_error"] for r in rs]),
                }
        rates = {
            f: [c["success_rate"] for k, c in cells.items() if k.endswith(f"/{f}")]
            for f in FRICTIONS
        }
        valid = {f: [x for x in v if x is not None] for f, v in rates.items()}
        plan = [t for r in mine for t in r.get("plan_ms", [])]
        ci = wilson_interval(sum(bool(r["success"]) for r in mine), len(mine))
        distance = {
            _cm_label(distance_edges, d): _time_cell(
                [r for r in mine if r.get("distance_bin") == d]
            )
            for d in range(len(distance_edges) - 1)
        }
        per_object = {o: _rate_cell([r for r in mine if r.get("object_id") == o]) for o in objects}
        out["methods"][m] = {
            "cells": cells,
            "distance": distance,
            "objects": per_object,
            "success_rate": _mean(valid["A"] + valid["B"]),
            "success_ci95": None if ci is None else [round(ci[0], 4), round(ci[1], 4)],
            "success_rate_A": _mean(valid["A"]),
            "success_rate_B": _mean(valid["B"]),
            "completion_time_s": _mean([r["completion_time"] for r in mine if r["success"]]),
            "max_tilt_deg_success": _mean(
                [r["max_tilt"] for r in mine if r["success"] and "max_tilt" in r]
            ),
            "plan_ms_mean": _mean(plan),
            "plan_ms_p95": float(np.percentile(plan, 95)) if plan else None,
        }
    out["targets"] = _targets(out["methods"])
    return out


def _targets(methods: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """The issue's targets, checked on the measured numbers (None where a method is missing)."""
    cl = methods.get("closed_loop")
    if cl is None or cl["success_rate"] is None:
        return {}
    t: dict[str, Any] = {"closed_loop_at_least_80pct": cl["success_rate"] >= 0.8}
    if cl["success_rate_A"] is not None and cl["success_rate_B"] is not None:
        gap = abs(cl["success_rate_A"] - cl["success_rate_B"])
        t["friction_B_within_10_points"] = bool(gap <= 0.10 + 1e-9)  # either way
    for base in ("wrist_only", "open_loop"):
        if base in methods and methods[base]["success_rate"] is not None:
            gap = cl["success_rate"] - methods[base]["success_rate"]
            t[f"35_points_above_{base}"] = gap >= 0.35
    if cl["plan_ms_p95"] is not None:
        t["replan_10hz_one_core"] = cl["plan_ms_p95"] < 100.0
    return t


def _cm_label(edges: Sequence[float], i: int) -> str:
    """``"0-15 cm"`` for distance bin ``i`` of ``edges`` [m]."""
    return f"{100 * edges[i]:g}-{100 * edges[i + 1]:g} cm"


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.0f}"


def _interval(ci: Sequence[float] | None) -> str:
    return "-" if ci is None else f"{_pct(ci[0])}-{_pct(ci[1])}"


def _rate_text(c: Mapping[str, Any]) -> str:
    """``"83 [55-95] n=12"``: a success cell with its 95 % interval and rollout count."""
    if not c["episodes"]:
        return "- (n=0)"
    return f"{_pct(c['success_rate'])} [{_interval(c.get('success_ci95'))}] n={c['episodes']}"


def _time_text(c: Mapping[str, Any]) -> str:
    """``"3.1 [2.5-3.7] n=5/12"``: mean completion time of the successes, its 95 % t
    interval, successes / rollouts."""
    t, ci = c["completion_time_s"], c.get("completion_time_ci95")
    value = "-" if t is None else f"{t:.2f}"
    inner = "" if ci is None else f" [{ci[0]:.2f}-{ci[1]:.2f}]"
    return f"{value}{inner} n={c['successes']}/{c['episodes']}"


def _grid(head: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    return lines + ["| " + " | ".join(r) + " |" for r in rows]


def markdown_table(
    metrics: Mapping[str, Any],
    edges: Sequence[float],
    notes: Mapping[str, str] | None = None,
) -> str:
    """The paper's tables: success [%] per yaw bin x friction (with the average, its interval,
    time, tilt and plan latency), completion time per goal-distance bin, success per object;
    ``notes`` (method -> its placement and planner in words) are listed under the first."""
    cols = [f"{bin_label(edges, b)}/{f}" for b in range(len(edges) - 1) for f in FRICTIONS]
    head = [
        "Method",
        *[f"{c.replace('/', ' deg, ')}" for c in cols],
        "Avg",
        "95 % CI",
        "Time [s]",
        "Tilt [deg]",
        "Plan [ms]",
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for m, v in metrics["methods"].items():
        t = v["completion_time_s"]
        p = v["plan_ms_mean"]
        tilt = v.get("max_tilt_deg_success")
        row = [
            m,
            *[_rate_text(v["cells"][c]) for c in cols],
            _pct(v["success_rate"]),
            _interval(v.get("success_ci95")),
            "-" if t is None else f"{t:.2f}",
            "-" if tilt is None else f"{tilt:.1f}",
            "-" if p is None else f"{p:.1f}",
        ]
        lines.append("| " + " | ".join(row) + " |")
    n = {c["episodes"] for v in metrics["methods"].values() for c in v["cells"].values()}
    lines.append("")
    per_cell = "/".join(map(str, sorted(n)))
    objects = ", ".join(metrics.get("objects", [])) or "-"
    where = f"the {metrics.get('split', 'test')} objects ({objects}), never trained on"
    lines.append(
        f"Success [%] of closed-loop relocation on {where} ({per_cell}"
        " rollouts per cell); friction A seen in training, B unseen. Each cell: rate [95 % Wilson"
        " interval] n=rollouts. Time: mean completion time of successful rollouts. Tilt: their"
        " mean largest tilt of the object from its rest pose (a rollout fails once it tilts past"
        " max_tilt). Plan: mean wall time of one re-plan. 95 % CI: Wilson interval of Avg over"
        " the method's rollouts (sampling noise only, not the training seed's: see"
        " benchmarks/evaluate_seeds.py for the spread over training seeds)."
    )
    if notes:
        lines += ["", "Methods (the headline row is closed_loop, the learned chain only):", ""]
        lines += [f"- `{m}`: {notes[m]}" for m in metrics["methods"] if m in notes]
    methods = metrics["methods"]
    first = next(iter(methods.values()), {})
    dist = list(first.get("distance", {}))
    if dist:
        lines += ["", "Completion time [s] per goal distance:", ""]
        rows = [[m, *[_time_text(v["distance"][d]) for d in dist]] for m, v in methods.items()]
        lines += _grid(["Method", *dist], rows)
        lines += [
            "",
            "Each cell: mean completion time of the successful rollouts [95 % Student-t"
            " interval] n=successes/rollouts; bins without rollouts lie outside goal_distance.",
        ]
    objs = list(first.get("objects", {}))
    if objs:
        lines += ["", "Success [%] per object:", ""]
        rows = [[m, *[_rate_text(v["objects"][o]) for o in objs]] for m, v in methods.items()]
        lines += _grid(["Method", *objs], rows)
        lines += ["", "Each cell: rate [95 % Wilson interval] n=rollouts, over every cell."]
    return "\n".join(lines) + "\n"


def plot_rows(metrics: Mapping[str, Any]) -> list[dict[str, Any]]:
    """Rows ``method, cell, success_rate`` for ``dvc plots`` (bar chart per cell)."""
    rows = []
    for m, v in metrics["methods"].items():
        for cell, c in v["cells"].items():
            rate = c["success_rate"]
            rows.append({"method": m, "cell": cell, "success_rate": 0.0 if rate is None else rate})
    return rows


def write_csv(path: Path, rows: Sequence[Mapping[str, Any]]) -> None:
    """Writes ``rows`` as CSV (the first row's keys are the header; no rows: an empty file)."""
    buf = io.StringIO()
    if rows:
        writer = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
    path.write_text(buf.getvalue())
