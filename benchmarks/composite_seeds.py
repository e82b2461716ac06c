"""The composite table over training seeds (issue 28): each run's rows side by side, their mean
and spread over the residuals' training seeds.

Every ``--runs`` directory is a data tree with a gathered composite artifact. The runs
differ only in the residuals' training seeds (``stabilize.seed``, ``compose.seed``), so their
rollouts use the same evaluation seeds and the same upstream. Runs whose composite settings or
evaluation seeds differ are refused, and so are two runs with the same training seeds. The
rows compared are the ones every run has. Per row, the table gives each run's average composite
success with its 95 % interval over rollouts, then the mean over the runs and the sample
standard deviation (n - 1) with the range. The preservation ratios come as means over the runs.
The per-pair table does the same for one row (``--row``, default ``ours``).

``--select`` adds an analysis row, not a method of the table: for each pair, take the run
whose Task-B residual ended its training with the highest training success. That figure is
the mean of the last PPO iteration's episodes in the compose stage's own training environment
(``summary.json``); ties go to the first run. Report that run's composite success on the pair.
The choice uses training statistics only and no evaluation rollout; it is what "train N seeds,
keep the best by training success" would give. Its interval is the Wilson interval of the
chosen rollouts.

Usage::

    python -m benchmarks.composite_seeds --runs /tmp/study28/data /tmp/study28s1/data \\
        /tmp/study28s2/data [--row ours] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

SAME = ("seeds", "rollouts_per_seed", "rollouts_per_pair", "pairs")
"""Composite settings that must agree for runs to be compared."""


def _manifest_params(run: Path, stage: str) -> dict:
    for m in sorted((run / stage).glob("shard-*/manifest.json")):
        return json.loads(m.read_text())["params"]
    sys.exit(f"{run / stage}: no shard manifest; --runs needs data trees with that stage")


def load_run(run: Path) -> dict:
    """One run's composite metrics, its training seeds and evaluation settings."""
    path = run / "composite" / "gathered" / "metrics.json"
    if not path.is_file():
        sys.exit(f"{path}: missing; run the composite stage on {run} first")
    metrics = json.loads(path.read_text())
    params = _manifest_params(run, "composite")
    composite = params.get("composite", {})
    return {
        "run": str(run),
        "metrics": metrics,
        "training": (
            int(params.get("stabilize", {}).get("seed", 0)),
            int(params.get("compose", {}).get("seed", 0)),
        ),
        "evaluation": {
            "seed": composite.get("seed"),
            **{k: metrics.get(k) for k in SAME},
        },
    }


def check(runs: list[dict]) -> None:
    """Exit with a one-line error unless the runs differ only in their training seeds."""
    first = runs[0]
    for r in runs[1:]:
        if r["evaluation"] != first["evaluation"]:
            keys = [k for k in first["evaluation"] if r["evaluation"][k] != first["evaluation"][k]]
            sys.exit(
                f"{r['run']}: composite settings {keys} differ from {first['run']}'s; the runs "
                "must share evaluation seeds and pairs"
            )
    seen = {}
    for r in runs:
        if r["training"] in seen:
            sys.exit(
                f"{r['run']} and {seen[r['training']]} have the same training seeds "
                f"(stabilize, compose) = {r['training']}"
            )
        seen[r["training"]] = r["run"]


def spread(values: list[float]) -> dict:
    """Mean, sample standard deviation (n - 1; 0 for one value) and range."""
    return {
        "mean": statistics.fmean(values),
        "sd": statistics.stdev(values) if len(values) > 1 else 0.0,
        "min": min(values),
        "max": max(values),
    }


def summarize(runs: list[dict], row: str) -> dict:
    """Per row (those every run has) each run's figures and the spread; per pair for ``row``."""
    rows = [m for m in runs[0]["metrics"]["rows"] if all(m in r["metrics"]["rows"] for r in runs)]
    out: dict = {"training": [r["training"] for r in runs], "rows": {}, "pairs": {}}
    for m in rows:
        per = [r["metrics"]["rows"][m]["mean"] for r in runs]
        pres = [r["metrics"]["preservation"]["methods"][m] for r in runs]
        out["rows"][m] = {
            "runs": per,
            **spread([p["success_rate"] for p in per]),
            "a": statistics.fmean(p["a"] for p in pres),
            "b": statistics.fmean(p["b"] for p in pres),
        }
    if row in rows:
        for pair in runs[0]["metrics"]["rows"][row]["pairs"]:
            vals = [r["metrics"]["rows"][row]["pairs"][pair]["success_rate"] for r in runs]
            out["pairs"][pair] = {"runs": vals, **spread(vals)}
    return out


def select(runs: list[dict], row: str) -> dict:
    """Per pair the run whose Task-B residual had the highest final training success, and the
    composite success of ``row`` there (module docstring)."""
    from stages.compose.names import residual_name
    from stages.compose.reader import residual_summary
    from stages.primitives.reader import wilson

    picks, k, n = {}, 0, 0
    for pair in runs[0]["metrics"]["rows"][row]["pairs"]:
        task_a, task_b = pair.split("/")
        train = []
        for r in runs:
            dirs = sorted((Path(r["run"]) / "compose").glob("shard-*"))
            summary = residual_summary(dirs, residual_name("task_b", task_a, task_b))
            train.append(float(summary["final_success"]))
        best = max(range(len(runs)), key=lambda i: (train[i], -i))
        cell = runs[best]["metrics"]["rows"][row]["pairs"][pair]
        picks[pair] = {"run": best, "training_success": train, "success": cell["success_rate"]}
        k, n = k + int(cell["successes"]), n + int(cell["rollouts"])
    mean = statistics.fmean(p["success"] for p in picks.values())
    return {"pairs": picks, "mean": mean, "ci95": wilson(k, n)}


def _pct(x: float) -> str:
    return f"{100 * x:.1f}"


def table(s: dict, row: str) -> str:
    seeds = [f"seed {c}" if a == c else f"seeds {a}/{c}" for a, c in s["training"]]
    lines = [
        "| row | " + " | ".join(seeds) + " | mean | sd | range | A-side | B-side |",
        "|---|" + "---|" * (len(seeds) + 5),
    ]
    for m, v in s["rows"].items():
        cells = [
            f"{_pct(p['success_rate'])} [{_pct(p['ci95'][0])}, {_pct(p['ci95'][1])}]"
            for p in v["runs"]
        ]
        lines.append(
            f"| {m} | " + " | ".join(cells) + f" | {_pct(v['mean'])} | {_pct(v['sd'])} | "
            f"{_pct(v['min'])}-{_pct(v['max'])} | {v['a']:.3f} | {v['b']:.3f} |"
        )
    if "selected" in s:
        sel = s["selected"]
        lo, hi = sel["ci95"]
        lines += [
            "",
            f"{row}, per pair the run with the highest final training success of its Task-B "
            f"residual (an analysis, not a row): {_pct(sel['mean'])} [{_pct(lo)}, {_pct(hi)}]",
        ]
    if s["pairs"]:
        lines += [
            "",
            f"Per pair, {row}:",
            "",
            "| pair | "
            + " | ".join(seeds)
            + " | mean | sd |"
            + (" training success per run | selected |" if "selected" in s else ""),
            "|---|" + "---|" * (len(seeds) + 2) + ("---|---|" if "selected" in s else ""),
        ]
        for pair, v in s["pairs"].items():
            extra = ""
            if "selected" in s:
                p = s["selected"]["pairs"][pair]
                train = " / ".join(f"{x:.2f}" for x in p["training_success"])
                extra = f" {train} | {seeds[p['run']]}: {_pct(p['success'])} |"
            lines.append(
                f"| {pair} | "
                + " | ".join(_pct(x) for x in v["runs"])
                + f" | {_pct(v['mean'])} | {_pct(v['sd'])} |"
                + extra
            )
    return "\n".join(lines)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", nargs="+", type=Path, required=True, help="data trees")
    ap.add_argument("--row", default="ours", help="the row of the per-pair table")
    ap.add_argument("--json", type=Path, help="write the summary as JSON")
    ap.add_argument(
        "--select", action="store_true", help="add the pick-by-training-success analysis"
    )
    a = ap.parse_args(argv)
    if len(a.runs) < 2:
        sys.exit(f"--runs needs at least 2 data trees for a spread, got {len(a.runs)}")
    runs = [load_run(r) for r in a.runs]
    check(runs)
    s = summarize(runs, a.row)
    if not s["rows"]:
        sys.exit("the runs share no composite row")
    if a.select:
        if a.row not in s["rows"]:
            sys.exit(f"--select: row {a.row!r} is not in every run; shared: {sorted(s['rows'])}")
        s["selected"] = select(runs, a.row)
    print(table(s, a.row))
    if a.json is not None:
        a.json.write_text(json.dumps(s, indent=1))


if __name__ == "__main__":
    main()
