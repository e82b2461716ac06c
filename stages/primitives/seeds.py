"""Success over training seeds: the primitives stage's metrics of several runs that differ only
in ``primitives.train_seed``, summarized per skill and controller.

A policy's success moves more between training seeds than between settings (docs/experiments.md),
so one seed's rate and its Wilson interval say little about the method. :func:`seed_summary`
gives, per skill, every seed's rate with its Wilson 95 % interval (the episodes' sampling
error), the mean over seeds, the seeds' sample standard deviation and min-max, and a Student-t
95 % interval of the mean over seeds (the training seed as the random unit, clipped to [0, 1]);
:func:`seed_table` writes it as a Markdown table.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from scipy.special import stdtrit  # Student's t quantile (scipy.stats costs ~1 s to import)

from stages.primitives.demos import wilson

__all__ = ["seed_summary", "seed_table"]


def _over_seeds(rates: Sequence[float]) -> dict[str, Any]:
    r = np.asarray(rates, dtype=np.float64)
    mean = float(r.mean())
    sd = float(r.std(ddof=1)) if len(r) > 1 else 0.0
    half = float(stdtrit(len(r) - 1, 0.975) * sd / np.sqrt(len(r))) if len(r) > 1 else 0.0
    return {
        "mean": round(mean, 4),
        "sd": round(sd, 4),
        "min": round(float(r.min()), 4),
        "max": round(float(r.max()), 4),
        "ci95_mean": [round(max(0.0, mean - half), 4), round(min(1.0, mean + half), 4)],
    }


def seed_summary(runs: Mapping[int, Mapping[str, Any]]) -> dict[str, Any]:
    """Per skill and controller, over training seeds.

    Args:
        runs: training seed -> that run's primitives metrics (``metrics/primitives.json`` or
            :meth:`Primitives.metrics`: skill -> controller -> ``episodes``, ``success_rate``).

    Raises:
        ValueError: no runs, or runs that do not hold the same skills.
    """
    if not runs:
        raise ValueError("seed_summary needs the metrics of at least one training seed")
    skills = [sorted(m) for m in runs.values()]
    if any(s != skills[0] for s in skills):
        raise ValueError(f"the runs hold different skills: {skills}")
    out: dict[str, Any] = {}
    for skill in skills[0]:
        for controller in ("expert", "policy"):
            per = {}
            for seed, m in sorted(runs.items()):
                row = m[skill][controller]
                n = int(row["episodes"])
                k = int(round(row["success_rate"] * n))
                lo, hi = wilson(k, n)
                per[seed] = {"successes": k, "episodes": n, "ci95": [round(lo, 4), round(hi, 4)]}
            rates = [p["successes"] / p["episodes"] for p in per.values()]
            out.setdefault(skill, {})[controller] = {"seeds": per, **_over_seeds(rates)}
    return out


def seed_table(summary: Mapping[str, Any], order: Sequence[str] | None = None) -> str:
    """The summary as a Markdown table: one row per skill, every seed's policy success, the
    mean with its t interval, the spread, and the expert beside it (its mean and min)."""
    skills = list(order or summary)
    seeds = list(summary[skills[0]]["policy"]["seeds"])
    head = ["skill", *(f"seed {s}" for s in seeds), "mean [95 % t over seeds]", "sd (min-max)"]
    head.append("expert mean (min)")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for skill in skills:
        p, e = summary[skill]["policy"], summary[skill]["expert"]
        cells = [skill]
        for s in seeds:
            x = p["seeds"][s]
            lo, hi = (round(100 * v) for v in x["ci95"])
            cells.append(f"{x['successes']}/{x['episodes']} [{lo}-{hi}]")
        lo, hi = (round(100 * v, 1) for v in p["ci95_mean"])
        cells.append(f"{100 * p['mean']:.1f} % [{lo}-{hi}]")
        cells.append(f"{100 * p['sd']:.1f} ({100 * p['min']:.0f}-{100 * p['max']:.0f})")
        cells.append(f"{100 * e['mean']:.1f} % ({100 * e['min']:.0f})")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
