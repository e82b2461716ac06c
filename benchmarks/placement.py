"""Placement quality of the learned contact-building policy alone (issue 30), no rollouts.

For every task of the evaluation grid (``evaluate.*``: split, seed, episodes_per_cell, ...),
draws ``--samples`` placements of the train artifact's ``contact`` model from the task's
observed cloud and goal, exactly as ``closed_loop`` draws its one (sample 0 *is* its
placement), and judges each kinematically (:mod:`stages.evaluate.placement_quality`): pads on
the surface, penetration, pushing side. ``--expert`` also judges the scripted expert's
privileged placement (a reference for the thresholds)::

    python -m benchmarks.placement --data /tmp/place/data --samples 8 --expert \\
        [--set evaluate.split=validation] [--json out.json]

The parameters are read like ``python -m pipeline.stage evaluate`` reads them (params.yaml,
``--profile``, ``--set``); the data artifacts under ``--data`` must match them, the train
artifact (and ``--contact``'s, whose contact model replaces it) is only verified intact, so
contact models trained with other ``train.contact`` settings are compared on the same tasks.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from collections import Counter
from pathlib import Path

from pipeline import artifacts
from pipeline.config import apply_overrides, load_params
from pipeline.registry import (
    UpstreamView,
    all_stages,
    get_stage,
    load_stage_package,
    upstream_closure,
)
from pipeline.upstream import load_configs, load_upstream, stage_params_hash
from stages.decompose.reader import object_dirs
from stages.evaluate.placement_quality import (
    QualityThresholds,
    grid_tasks,
    quality_summary,
    task_placements,
)
from stages.evaluate.report import wilson_interval
from stages.evaluate.tasks import evaluated_objects
from stages.train.reader import model_dirs

ROOT = Path(__file__).resolve().parents[1]


def _shards(root: Path) -> list[Path]:
    """The shard directories of a stage root, or the one shard ``root``."""
    return [root] if (root / artifacts.MANIFEST).is_file() else sorted(root.glob("shard-*"))


def _rate(s: dict, key: str) -> str:
    c = s[key]
    lo, hi = c["ci95"]
    pct = f"{100 * c['rate']:.0f} % [{100 * lo:.0f}-{100 * hi:.0f}]"
    return f"{c['count']} / {s['placements']} = {pct}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=ROOT / "data", help="artifact root")
    ap.add_argument("--params", type=Path, default=ROOT / "params.yaml")
    ap.add_argument("--profile", default="default")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="K=V")
    ap.add_argument("--samples", type=int, default=8, help="placements per task (>= 1)")
    ap.add_argument("--tasks", type=int, default=0, help="first N tasks only (0: all)")
    ap.add_argument(
        "--objects",
        help="comma-separated object ids instead of evaluate.split's part (e.g. training "
        "objects: how well the policy fits its own data; never tune on test objects)",
    )
    ap.add_argument("--expert", action="store_true", help="also judge the expert's placement")
    ap.add_argument(
        "--rollouts",
        action="store_true",
        help="also run closed_loop's rollout of every task (as the evaluate stage does)",
    )
    ap.add_argument("--surface", type=float, default=QualityThresholds.surface)
    ap.add_argument("--min-pads", type=int, default=QualityThresholds.min_pads)
    ap.add_argument(
        "--contact",
        type=Path,
        help="a train artifact (data/train or a shard) whose contact model replaces the "
        "--data one's (e.g. trained alone with --set train.models=[contact])",
    )
    ap.add_argument("--json", type=Path, help="also write the summary and verdicts here")
    args = ap.parse_args(argv)
    if args.samples < 1:
        print(f"error: --samples must be >= 1, got {args.samples}", file=sys.stderr)
        return 2
    load_stage_package()
    sections = load_params(args.params, args.profile)
    known = list(all_stages())
    sections = apply_overrides(sections, args.overrides, known)
    configs = load_configs(sections, upstream_closure("evaluate"))
    cfg = configs["evaluate"]
    th = QualityThresholds(args.surface, args.min_pads, cfg.penetration_limit)
    data = args.data.resolve()
    up = {
        dep: load_upstream(dep, configs[dep], data, stage_params_hash(dep, configs))
        for dep in get_stage("evaluate").reads(cfg)
        if dep != "train"
    }
    # the train artifact: checked for integrity, not against params.yaml (a contact model
    # trained alone, or with other train params, is compared on the same tasks)
    shards = _shards(data / "train")
    if args.contact is not None:
        shards += _shards(args.contact.resolve())
    manifests = tuple(artifacts.verify_shard(d) for d in shards)
    if "contact" not in model_dirs(shards):
        print(f"error: no contact model in the train shards {shards}", file=sys.stderr)
        return 2
    up["train"] = UpstreamView("train", tuple(shards), manifests, configs["train"])
    dirs = up["decompose"].shard_dirs
    objects = evaluated_objects(cfg, up["decompose"].config.split, dirs, object_dirs(dirs))
    if args.objects:
        objects = tuple(args.objects.split(","))
        missing = [o for o in objects if o not in object_dirs(dirs)]
        if missing:
            print(
                f"error: --objects {missing} not in the decompose artifact; valid: "
                f"{sorted(object_dirs(dirs))}",
                file=sys.stderr,
            )
            return 2
    items = grid_tasks(cfg, objects)
    if args.tasks:
        items = items[: args.tasks]
    t0 = time.process_time()
    rows = [
        task_placements(it, cfg, up, args.samples, th, args.expert, args.rollouts) for it in items
    ]
    cpu = time.process_time() - t0
    learned = [v for r in rows for v in r["learned"]]
    first = [r["learned"][0] for r in rows]
    out = {
        "split": cfg.split,
        "objects": list(objects),
        "tasks": len(rows),
        "samples_per_task": args.samples,
        "thresholds": dataclasses.asdict(th),
        "learned": quality_summary(learned),
        "closed_loop_sample": quality_summary(first),
        "cpu_s": round(cpu, 2),
    }
    if args.expert:
        out["expert"] = quality_summary([r["expert"] for r in rows])
    if args.rollouts:
        wins = sum(r["success"] for r in rows)
        lo, hi = wilson_interval(wins, len(rows)) or (0.0, 0.0)
        modes = Counter(r["failure"] for r in rows)
        out["closed_loop"] = {
            "successes": wins,
            "rollouts": len(rows),
            "ci95": [lo, hi],
            "modes": dict(sorted(modes.items())),
        }
    print(
        f"split {cfg.split} {list(objects)}: {len(rows)} tasks x {args.samples} samples, "
        f"{cpu:.1f} CPU-s"
    )
    print("| placements | good | pads on surface | no penetration | pushing side | pads on |")
    print("|---|---|---|---|---|---|")
    for name in ("learned", "closed_loop_sample", "expert"):
        if name in out:
            s = out[name]
            print(
                f"| {name} | {_rate(s, 'good')} | {_rate(s, 'contact')} | "
                f"{_rate(s, 'clean')} | {_rate(s, 'right_side')} | "
                f"{100 * s['pads_on_fraction']:.0f} % |"
            )
    if args.rollouts:
        c = out["closed_loop"]
        print(
            f"closed_loop: {c['successes']} / {c['rollouts']} "
            f"[{100 * c['ci95'][0]:.0f}-{100 * c['ci95'][1]:.0f} %]; {c['modes']}"
        )
    if args.json:
        args.json.write_text(json.dumps({**out, "rows": rows}, indent=2, sort_keys=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
