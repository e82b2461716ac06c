"""From rollout records to the composite stage's outputs: metrics, tables, CSVs.

Every number is a function of the records (and the primitives' standalone rates the shards
store beside them), so one shard or many give the same outputs. Records of the main rows carry
``selector = "release"``; those of the selector comparison carry the selector's name, its mask
and the mask's release retention.
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from stages.composite.methods import ORDERING
from stages.composite.preservation import TARGETS, preservation
from stages.composite.report import aggregate
from stages.composite.selection import Pick
from stages.composite.table import markdown, plot_rows, selector_rows

__all__ = ["compute", "csv_text", "headline", "write_outputs"]

MAIN = "release"


def csv_text(rows: Sequence[Mapping[str, Any]]) -> str:
    """Rows as CSV (columns: the union of keys in first-seen order)."""
    cols = list(dict.fromkeys(k for r in rows for k in r))
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: r.get(k, "") for k in cols})
    return buf.getvalue()


def _ordered(values) -> list:
    return list(dict.fromkeys(values))


def _targets(rows: Mapping[str, Any], pres: Mapping[str, Any]) -> dict[str, Any]:
    mean = {m: v["mean"]["success_rate"] for m, v in rows.items()}
    out: dict[str, Any] = {}
    if mean.get("ours") is not None:
        out["ours_at_least_80pct"] = mean["ours"] >= 0.80
    chain = [m for m in ORDERING if mean.get(m) is not None]
    if len(chain) == len(ORDERING):
        out["ordering_frozen_decomp_fullres_ourszs_ours"] = all(
            mean[a] < mean[b] for a, b in zip(chain, chain[1:], strict=False)
        )
    if mean.get("no_task_a") is not None and mean.get("ours") is not None:
        out["no_task_a_collapses"] = mean["no_task_a"] < 0.5 * mean["ours"]
    ours = pres["methods"].get("ours")
    if ours and ours["a"] is not None and ours["b"] is not None:
        out["preservation_a_at_least_0.81"] = ours["a"] >= TARGETS["a"]
        out["preservation_b_at_least_0.89"] = ours["b"] >= TARGETS["b"]
    return out


def compute(
    records: Sequence[Mapping[str, Any]],
    standalone: Mapping[str, float],
    settings: Mapping[str, Any],
) -> dict[str, Any]:
    """Metrics of every row and the selector comparison.

    Args:
        records: every rollout record.
        standalone: skill -> its frozen policy's standalone success rate.
        settings: ``seeds``, ``rollouts_per_seed``, ``training`` (a line), ``methods``,
            ``selector_methods`` (row orders).
    """
    main = [r for r in records if r["selector"] == MAIN]
    pairs = _ordered(r["pair"] for r in main)
    methods = [m for m in settings["methods"] if any(r["method"] == m for r in main)]
    rows = aggregate(main, methods, pairs)
    pres = preservation(main, methods, pairs, standalone)
    sel_records = [r for r in records if r["selector"] != MAIN]
    picks = [
        Pick(r["selector"], r["pair"], r["mask"], float(r["mask_retention"]), "")
        for r in {(r["selector"], r["pair"]): r for r in sel_records}.values()
    ]
    sel = selector_rows(picks, sel_records, settings["selector_methods"]) if picks else None
    return {
        "rows": rows,
        "preservation": pres,
        "selectors": sel,
        "targets": _targets(rows, pres),
        "pairs": pairs,
        "rollouts_per_pair": settings["seeds"] * settings["rollouts_per_seed"],
        "seeds": settings["seeds"],
        "rollouts_per_seed": settings["rollouts_per_seed"],
        "training": settings.get("training", ""),
    }


def headline(metrics: Mapping[str, Any]) -> dict[str, Any]:
    """The DVC metrics: per row the mean composite success, its interval, the preservation
    ratios and the failure fractions; per (row, pair) the success; the targets."""
    out: dict[str, Any] = {}
    pres = metrics["preservation"]["methods"]
    for m, v in metrics["rows"].items():
        out[m] = {
            "success_rate": v["mean"]["success_rate"],
            "ci95": v["mean"]["ci95"],
            "rollouts": v["mean"]["rollouts"],
            "preservation_a": pres[m]["a"],
            "preservation_b": pres[m]["b"],
            "failures": v["failures"]["fractions"],
            "pairs": {p: c["success_rate"] for p, c in v["pairs"].items()},
        }
    if metrics.get("selectors"):
        out["selectors"] = {
            k: {m: c["success_rate"] for m, c in per.items()}
            for k, per in metrics["selectors"]["means"].items()
        }
    out["targets"] = metrics["targets"]
    out["rollouts_per_pair"] = metrics["rollouts_per_pair"]
    return out


def write_outputs(
    metrics: Mapping[str, Any], records: Sequence[Mapping[str, Any]], out: Path
) -> None:
    """table.md, metrics.json, rollouts.csv and plots/success.csv under ``out``."""
    out = Path(out)
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2, sort_keys=True))
    sel = {"selectors": metrics["selectors"]} if metrics.get("selectors") else {}
    (out / "table.md").write_text(
        markdown({"rows": metrics["rows"], **sel}, metrics["preservation"], metrics)
    )
    (out / "rollouts.csv").write_text(csv_text(records))
    (out / "plots").mkdir(exist_ok=True)
    (out / "plots" / "success.csv").write_text(csv_text(plot_rows(metrics["rows"])))
