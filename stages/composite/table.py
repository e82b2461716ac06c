"""The composite evaluation's Markdown tables and ``dvc plots`` rows.

Three tables: the rows (average composite success with its 95 % interval, S_A and S_B alone,
the preservation ratios and the failure modes), composite success per pair and row, and the
mask-selector comparison. The header states the rollout counts (the default profile runs fewer
than the seed's 8 x 32 = 256 per pair).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from stages.composite.methods import METHODS, NOTES, label
from stages.composite.report import FAILURE_MODES, composite_success, mean_over_pairs, rate_cell

__all__ = ["markdown", "plot_rows", "selector_rows"]

_MODE_NAMES = {
    "init_fail": "Init fail",
    "transition_fail": "Transition fail",
    "dropped_during_b": "Dropped during B",
    "b_fail": "B-fail",
}


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.1f}"


def _rate(cell: Mapping[str, Any]) -> str:
    if cell.get("success_rate") is None:
        return "-"
    lo, hi = cell["ci95"]
    return f"{_pct(cell['success_rate'])} [{_pct(lo)}-{_pct(hi)}]"


def _ratio(x: float | None) -> str:
    return "-" if x is None else f"{x:.3f}"


def _mean_of(values: Sequence[float | None]) -> float | None:
    vals = [v for v in values if v is not None]
    return sum(vals) / len(vals) if vals else None


def markdown(
    metrics: Mapping[str, Any],
    preservation: Mapping[str, Any],
    settings: Mapping[str, Any],
) -> str:
    """The tables as Markdown.

    Args:
        metrics: :func:`stages.composite.report.aggregate` of the main rows, plus
            ``"selectors"`` (:func:`selector_rows`' input: selector -> aggregate) if any.
        preservation: :func:`stages.composite.preservation.preservation` of the main rows.
        settings: ``rollouts_per_pair``, ``seeds``, ``rollouts_per_seed``, ``pairs`` (list),
            ``training`` (a line on the residuals' training seeds).
    """
    rows = metrics["rows"]
    pairs = list(settings["pairs"])
    n = settings["rollouts_per_pair"]
    lines = [
        "# Composite evaluation (DexCompose)",
        "",
        f"Composite success S_A*S_B [%] (object retained throughout AND Task B done), "
        f"{n} rollouts per pair and row ({settings['seeds']} evaluation seeds x "
        f"{settings['rollouts_per_seed']}; the seed: 8 x 32 = 256), averaged over "
        f"{len(pairs)} pairs; [95 % Wilson interval of the rollouts]. "
        f"{settings.get('training', '')}",
        "",
        "| Row | Avg composite | S_A | S_B | A-side | B-side | "
        + " | ".join(_MODE_NAMES[m] for m in FAILURE_MODES)
        + " |",
        "|---|---|---|---|---|---|" + "---|" * len(FAILURE_MODES),
    ]
    pres = preservation["methods"]
    for m, v in rows.items():
        s_a = _mean_of([c["s_a"] for c in v["pairs"].values()])
        s_b = _mean_of([c["s_b"] for c in v["pairs"].values()])
        fr = v["failures"]["fractions"]
        cells = [
            label(m),
            _rate(v["mean"]),
            _pct(s_a),
            _pct(s_b),
            _ratio(pres[m]["a"]),
            _ratio(pres[m]["b"]),
            *(_pct(fr[mode]) for mode in FAILURE_MODES),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    lines += [
        "",
        "S_A: Task A done and retained throughout; S_B: Task B done (each alone, for the "
        "record). Failure modes [% of rollouts]: the first stage that failed. Preservation "
        "ratios: A side = P(Task A done and retained throughout) / Task A's standalone success, "
        "B side = P(Task B done | Task A done) / Task B's standalone success (the primitives "
        "stage's frozen policies; targets 0.81 / 0.89); a row's ratio is its mean over pairs.",
        "",
        "Rows: " + "; ".join(f"{label(m)}: {NOTES.get(m, m)}" for m in rows) + ".",
        "",
        *_not_run(rows),
        "## Composite success per pair [%]",
        "",
        "| Pair | " + " | ".join(label(m) for m in rows) + " |",
        "|---|" + "---|" * len(rows),
    ]
    for p in pairs:
        lines.append(f"| {p} | " + " | ".join(_rate(rows[m]["pairs"][p]) for m in rows) + " |")
    lines += ["", *touch_table(rows)]
    sel = metrics.get("selectors")
    if sel:
        lines += ["", "## Mask selectors (the seed's four pairs)", ""]
        lines += selector_table(sel)
    return "\n".join(lines) + "\n"


def touch_table(rows: Mapping[str, Any]) -> list[str]:
    """What the held object touched besides the hand after Task A (each row's ``touches``)."""
    out = [
        "## What the held object touched after Task A [% of rollouts]",
        "",
        "Over the rollouts whose Task A was held (the transition and concurrent stages): the "
        "object in contact with the Task-B fixture or the table at any control step; and of the "
        "drops during Task B, the share that had touched the fixture by the drop.",
        "",
        "| Row | Held | Touched the fixture | Touched the table | Dropped during B | "
        "of them touching the fixture |",
        "|---|---|---|---|---|---|",
    ]
    for m, v in rows.items():
        t = v.get("touches")
        if t is None:
            continue
        out.append(
            f"| {label(m)} | {t['held']} | {_pct(t['fixture'])} | {_pct(t['table'])} | "
            f"{t['drops']} | {_pct(t['drops_touching_fixture'])} |"
        )
    return out


NOT_RUN = {
    "no_finger": "not in composite.methods; it needs the stabilizer_nofinger and task_b_nofinger "
    "residuals (mask 11111), which the default profile does not train (study and full do)",
}
"""Why a row of the paper may be missing from a run."""


def _not_run(rows: Mapping[str, Any]) -> list[str]:
    missing = [m for m in METHODS if m not in rows]
    if not missing:
        return []
    why = "; ".join(
        f"{label(m)} ({NOTES.get(m, '')}): {NOT_RUN.get(m, 'not in composite.methods')}"
        for m in missing
    )
    return [f"Not run: {why}.", ""]


def selector_table(sel: Mapping[str, Any]) -> list[str]:
    """The selector comparison's lines: per pair and selector the mask and each row's success."""
    methods = list(sel["methods"])
    lines = [
        "| Pair | Selector | Mask | Release retention | "
        + " | ".join(label(m) for m in methods)
        + " |",
        "|---|---|---|---|" + "---|" * len(methods),
    ]
    for row in sel["rows"]:
        cells = [row["pair"], row["selector"], row["mask"], f"{row['retention']:.2f}"]
        cells += [_rate(row["methods"][m]) for m in methods]
        lines.append("| " + " | ".join(cells) + " |")
    for kind, means in sel["means"].items():
        lines.append(
            f"| mean | {kind} | | | " + " | ".join(_rate(means[m]) for m in methods) + " |"
        )
    lines += [
        "",
        "Every selector's mask is rolled out by the same harness. Decomp. (no residuals) "
        "compares the masks fairly; Ours-ZS runs the stabilizer trained on the release stage's "
        "chosen mask, so it is only fair for the selector that chose it.",
    ]
    return lines


def selector_rows(
    picks: Sequence[Any], records: Sequence[Mapping[str, Any]], methods: Sequence[str]
) -> dict[str, Any]:
    """The selector comparison: per (pair, selector) its mask and each row's success.

    Args:
        picks: :class:`stages.composite.selection.Pick` per (selector, pair).
        records: the selector rollouts' records (with ``selector``).
        methods: the rows rolled out per selector.
    """
    rows, cells_by_kind = [], {}
    for p in picks:
        cells = {}
        for m in methods:
            rs = [
                r
                for r in records
                if r["selector"] == p.selector and r["pair"] == p.pair and r["method"] == m
            ]
            cells[m] = rate_cell(sum(composite_success(r) for r in rs), len(rs))
            cells_by_kind.setdefault(p.selector, {}).setdefault(m, []).append(cells[m])
        rows.append(
            {
                "pair": p.pair,
                "selector": p.selector,
                "mask": p.mask,
                "retention": round(p.retention, 4),
                "methods": cells,
            }
        )
    means = {
        k: {m: mean_over_pairs(cs) for m, cs in per.items()} for k, per in cells_by_kind.items()
    }
    return {"methods": list(methods), "rows": rows, "means": means}


def plot_rows(rows: Mapping[str, Any]) -> list[dict[str, Any]]:
    """``dvc plots`` rows: one per (row, pair) and one per row's average (pair ``mean``)."""
    out = []
    for m, v in rows.items():
        for p, c in v["pairs"].items():
            out.append({"method": label(m), "pair": p, "success_rate": c["success_rate"]})
        out.append({"method": label(m), "pair": "mean", "success_rate": v["mean"]["success_rate"]})
    return out
