"""Evaluation outputs: aggregated metrics, the paper-style markdown table, plot rows."""

from __future__ import annotations

import csv
import io
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "FRICTIONS",
    "aggregate",
    "bin_label",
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


def _mean(values: Sequence[float]) -> float | None:
    return float(np.mean(values)) if len(values) else None


def aggregate(
    records: Sequence[Mapping[str, Any]], methods: Sequence[str], edges: Sequence[float]
) -> dict[str, Any]:
    """Success rates per method and (yaw bin, friction) cell, averages, latency and targets.

    Args:
        records: one dict per rollout with ``method``, ``friction``, ``bin``, ``success``,
            ``completion_time``, ``position_error``, ``yaw_error``, ``plan_ms``.
        methods: the methods in table order.
        edges: yaw-bin edges [deg].
    """
    out: dict[str, Any] = {"methods": {}}
    for m in methods:
        mine = [r for r in records if r["method"] == m]
        cells = {}
        for b in range(len(edges) - 1):
            for f in FRICTIONS:
                rs = [r for r in mine if r["bin"] == b and r["friction"] == f]
                ok = [r for r in rs if r["success"]]
                cells[f"{bin_label(edges, b)}/{f}"] = {
                    "episodes": len(rs),
                    "success_rate": _mean([float(r["success"]) for r in rs]),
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
        out["methods"][m] = {
            "cells": cells,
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


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.0f}"


def _interval(ci: Sequence[float] | None) -> str:
    return "-" if ci is None else f"{_pct(ci[0])}-{_pct(ci[1])}"


def markdown_table(metrics: Mapping[str, Any], edges: Sequence[float]) -> str:
    """Success rates [%] like the paper's table: rows methods, columns yaw bin x friction."""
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
            *[_pct(v["cells"][c]["success_rate"]) for c in cols],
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
    where = (
        f"held-out objects ({objects})"
        if metrics.get("held_out", True)
        else f"VALIDATION objects seen in training ({objects}), not the held-out ones"
    )
    lines.append(
        f"Success [%] of closed-loop relocation on {where} ({per_cell}"
        " rollouts per cell); friction A seen in training, B unseen. Time: mean completion time of"
        " successful rollouts. Tilt: their mean largest tilt of the object from its rest pose (a"
        " rollout fails once it tilts past max_tilt). Plan: mean wall time of one re-plan."
        " 95 % CI: Wilson interval of Avg over the method's rollouts (sampling noise only, not"
        " the training seed's)."
    )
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
