"""The composite rows of one or more pairs with the residuals a data tree holds, on a
development seed stream: how Ours, Ours-ZS and −Task-A do against Decomp. (masks, no
learning), measured in the same run.

This is the harness behind docs/experiments.md's study-size tables (compose section, "Study
size"): the runtime (:func:`stages.compose.reader.run_composite`, the same code the composite
stage rolls out) with the pair's stabilizer from ``stabilize`` and Task-B residual from
``compose``. It reads one data tree for the upstream artifacts and the stabilizers, and the
Task-B residuals from ``--compose`` (default: the same tree), so a residual trained in another
tree (e.g. the old training order, with ``q_hold``) can run beside the same stabilizer.

The seed must not be a composite evaluation seed (``composite.seed``'s stream): a development
stream keeps the evaluation untouched.

Usage::

    python -m benchmarks.composite_rows --data /tmp/st/data --pairs GraspBall+PushButton \\
        --rollouts 24

``--views measured commanded`` runs every row under each of the frozen Task-B policy's views
of the preserved fingers (``compose.env.task_b_view``, :class:`stages.compose.terms.TaskBView`;
default: the view the compose artifact's residuals were trained with).
"""

from __future__ import annotations

import argparse
import collections
import itertools
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402

ROWS = ("Decomp.", "Ours-ZS", "-Task-A", "Ours")
MODES = ("success", "dropped_during_b", "b_fail", "transition_fail", "init_fail")


def _residuals(data: Path, compose: Path, task_a: str, task_b: str, rows):
    """{row: run_composite keyword arguments} for the rows."""
    from stages.compose.reader import load_task_b_residual
    from stages.stabilize.reader import load_stabilizer

    need_a = any(r in ("Ours-ZS", "Ours") for r in rows)
    need_b = any(r in ("-Task-A", "Ours") for r in rows)
    stab = load_stabilizer(sorted((data / "stabilize").glob("shard-*")), task_a) if need_a else None
    res = (
        load_task_b_residual(sorted((compose / "compose").glob("shard-*")), task_a, task_b)
        if need_b
        else None
    )
    kw = {
        "Decomp.": {},
        "Ours-ZS": {"stabilizer": stab},
        "-Task-A": {"b_residual": res},
        "Ours": {"stabilizer": stab, "b_residual": res},
    }
    return {r: kw[r] for r in rows}


def _evaluation_seeds(pairs, seeds: int = 64) -> set[int]:
    """The composite evaluation's base seeds of the pairs' Task As (``composite.seed`` of
    params.yaml, the first ``seeds`` of each: more than any profile uses)."""
    from pipeline.config import load_params
    from stages.composite.seeds import evaluation_seed

    params = load_params(Path(__file__).resolve().parents[1] / "params.yaml")
    base = int(params["composite"].get("seed", 0))
    return {
        evaluation_seed(base, p.split("+")[0], s) & 0xFFFFFFFF for p in pairs for s in range(seeds)
    }


def check_development_args(pairs, rollouts: int, seed: int) -> None:
    """Exits with a one-line error unless every pair is TaskA+TaskB, ``rollouts`` >= 1 and
    ``seed`` is not a composite evaluation seed of the pairs (a development stream)."""
    bad = [p for p in pairs if p.count("+") != 1]
    if bad:
        sys.exit(f"pairs must be TaskA+TaskB, got {bad}")
    if rollouts < 1:
        sys.exit(f"--rollouts must be >= 1, got {rollouts}")
    if seed & 0xFFFFFFFF in _evaluation_seeds(pairs):
        sys.exit(f"--seed {seed} is a composite evaluation seed; use a development seed")


def trained_view(compose: Path) -> str:
    """The ``compose.env.task_b_view`` a compose artifact was trained with ("measured" before
    the setting existed)."""
    import json

    for m in sorted((compose / "compose").glob("shard-*/manifest.json")):
        env = json.loads(m.read_text())["params"].get("compose", {}).get("env", {})
        return env.get("task_b_view", "measured")
    return "measured"


def run(data: Path, compose: Path, pairs, rows, rollouts: int, seed: int, transition: int, views):
    from compose_env import _world

    from stages.compose.reader import run_composite

    out = []
    for pair in pairs:
        world, pcfg = _world(data, pair)
        task_a, task_b = pair.split("+")
        for (row, kw), view in itertools.product(
            _residuals(data, compose, task_a, task_b, rows).items(), views
        ):
            t0 = time.process_time()
            recs = run_composite(
                world,
                row,
                range(rollouts),
                seed,
                pcfg,
                num_envs=4,
                transition_steps=transition,
                task_b_view=view,
                **kw,
            )
            modes = collections.Counter(r["failure_mode"] or "success" for r in recs)
            out.append(
                {
                    "pair": pair,
                    "row": row,
                    "view": view,
                    "n": len(recs),
                    **{m: modes.get(m, 0) for m in MODES},
                    "progress": float(np.mean([r["task_b_progress"] for r in recs])),
                    "cpu_s": time.process_time() - t0,
                }
            )
    return out


def table(rows: list[dict]) -> str:
    """Markdown: per pair and row the outcomes, and success against Decomp. of the same pair
    and view (the baseline of the same run; "-" where Decomp. had none)."""
    base = {(r["pair"], r["view"]): r["success"] for r in rows if r["row"] == "Decomp."}
    lines = [
        "| pair | row | Task-B view | n | success | dropped during B | B-fail | transition drop "
        "| init fail | B progress | success - Decomp. | CPU s |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        k = (r["pair"], r["view"])
        d = r["success"] - base[k] if k in base else None
        lines.append(
            f"| {r['pair']} | {r['row']} | {r['view']} | {r['n']} | {r['success']} | "
            f"{r['dropped_during_b']} | "
            f"{r['b_fail']} | {r['transition_fail']} | {r['init_fail']} | {r['progress']:.2f} | "
            f"{'-' if d is None else f'{d:+d}'} | {r['cpu_s']:.1f} |"
        )
    return "\n".join(lines)


def summary(rows: list[dict]) -> str:
    """Markdown: per row and view, the successes over every pair run, their share and its
    95 % Wilson interval (the composite stage's interval, ``stages.primitives.reader.wilson``).
    With the same rollouts per pair the share is also the mean over the pairs."""
    from stages.primitives.reader import wilson

    totals: dict[tuple[str, str], list[int]] = {}
    for r in rows:
        t = totals.setdefault((r["row"], r["view"]), [0, 0, 0])
        t[0], t[1], t[2] = t[0] + r["success"], t[1] + r["n"], t[2] + 1
    lines = [
        "| row | Task-B view | pairs | success | n | success [%] | 95 % interval [%] |",
        "|---|---|---|---|---|---|---|",
    ]
    for (row, view), (k, n, pairs) in totals.items():
        lo, hi = wilson(k, n)
        lines.append(
            f"| {row} | {view} | {pairs} | {k} | {n} | {100 * k / n:.1f} | "
            f"{100 * lo:.1f}-{100 * hi:.1f} |"
        )
    return "\n".join(lines)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True, help="upstream + stabilize artifacts")
    ap.add_argument("--compose", type=Path, help="the tree whose compose artifact to use")
    ap.add_argument("--pairs", nargs="+", required=True, help="TaskA+TaskB pairs")
    ap.add_argument("--rows", nargs="+", default=list(ROWS), help=f"of {', '.join(ROWS)}")
    ap.add_argument("--rollouts", type=int, default=24)
    ap.add_argument("--seed", type=int, default=777001, help="not a composite evaluation seed")
    ap.add_argument("--transition", type=int, default=25, help="transition steps")
    ap.add_argument(
        "--views", nargs="+", help="Task-B views (measured, commanded); default: as trained"
    )
    args = ap.parse_args(argv)
    bad = [r for r in args.rows if r not in ROWS]
    if bad:
        sys.exit(f"unknown rows {bad}; valid: {', '.join(ROWS)}")
    check_development_args(args.pairs, args.rollouts, args.seed)
    from stages.compose.config import TASK_B_VIEWS

    views = args.views or [trained_view(args.compose or args.data)]
    bad = [v for v in views if v not in TASK_B_VIEWS]
    if bad:
        sys.exit(f"unknown --views {bad}; valid: {', '.join(TASK_B_VIEWS)}")
    for tree in (args.data, args.compose or args.data):
        for stage in ("release", "stabilize", "compose") if tree == args.data else ("compose",):
            if not (tree / stage).is_dir():
                sys.exit(f"{tree / stage}: missing; --data needs the upstream artifacts")
    rows = run(
        args.data,
        args.compose or args.data,
        args.pairs,
        args.rows,
        args.rollouts,
        args.seed,
        args.transition,
        views,
    )
    print(table(rows))
    print()
    print(summary(rows))


if __name__ == "__main__":
    main()
