"""The composite stage: DexCompose's 16-pair composite evaluation, every row in one harness.

Work items (:mod:`.items`): chunks of ``chunk_size`` evaluation rollouts of one pair, each run
for every row (Frozen, Decomp., FullRes., Ours-ZS, Ours, -Finger, -Task-A, -Mask, -Trans.)
with the Task-A phase run once and restored for each row (:mod:`.rollouts`), and the
mask-selector rows (heuristic, task-aware, external chooser on the seed's four pairs) of that
Task A on the same Task-A phases.
Rollout seeds (:mod:`.seeds`) come from ``composite.seed`` on their own stream and are checked
against the training seeds. Shard layout::

    rollouts.csv                  one row per rollout (this shard's)
    mcap/<pair>_<row>_<k>.mcap    sample rollouts, finger links coloured by owner (Foxglove)

Stage-level outputs (every rollout; one shard or many give the same files), under
``data/composite/gathered/``::

    table.md                      the paper's tables: rows, per pair, selectors
    metrics.json                  the same numbers (``metrics/composite.json`` holds them too)
    rollouts.csv                  every rollout
    plots/success.csv             method, pair, success_rate (``dvc plots``)
"""

from __future__ import annotations

import json
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from pipeline.registry import ItemContext, ItemResult, ShardContext, ShardOutput, Stage, register
from stages.composite import items as planning
from stages.composite.config import CompositeConfig
from stages.composite.methods import label
from stages.composite.outputs import compute, csv_text, headline, write_outputs
from stages.composite.rollouts import run_item, standalone_rates, upstream_inputs
from stages.composite.seeds import check_disjoint, evaluation_seed, training_seeds
from stages.composite.selection import select_masks

__all__ = ["Composite"]


@register
class Composite(Stage):
    name = "composite"
    summary = "DexCompose's composite evaluation: 16 pairs x every baseline and ablation"
    config = CompositeConfig
    inputs = (
        "decompose",
        "contacts",
        "held_states",
        "held_policy",
        "primitives",
        "release",
        "stabilize",
        "compose",
    )
    outputs = "rollouts.csv, mcap/; gathered/: table.md, metrics.json, rollouts.csv, plots/"

    def plan(self, cfg: CompositeConfig, upstream: Mapping, repo_root: Path) -> list:
        compose_cfg, stab_cfg = upstream["compose"].config, upstream["stabilize"].config
        pairs = planning.pairs_of(cfg, compose_cfg)
        planning.check_residuals(cfg.methods, compose_cfg, stab_cfg)
        planning.check_residuals(cfg.selectors.methods, compose_cfg, stab_cfg)
        inputs = upstream_inputs(upstream)
        picks = (
            select_masks(
                upstream["release"].config.selector,
                cfg.selectors.kinds,
                cfg.selectors.pairs,
                inputs.mask_table(),
                inputs.finger_names(),
                cfg.selectors.choices_file,
                repo_root,
            )
            if cfg.selectors.kinds and cfg.selectors.pairs
            else []
        )
        per_pair = cfg.seeds * cfg.rollouts_per_seed
        task_as = dict.fromkeys(p.split("/")[0] for p in [*pairs, *(k.pair for k in picks)])
        evaluated = [evaluation_seed(cfg.seed, a, s) for a in task_as for s in range(cfg.seeds)]
        prim = upstream["primitives"].config
        check_disjoint(evaluated, training_seeds(compose_cfg.seed, [prim.seed, prim.training_seed]))
        check_disjoint(evaluated, training_seeds(stab_cfg.seed, [], stage="stabilize"))
        return planning.plan_items(cfg, pairs, picks, per_pair)

    def item_key(self, item, index: int) -> str:
        item = planning.Item(*item)
        pairs = "+".join(item.task_b)
        return f"{item.task_a}/{pairs}/{item.selector}/{item.start}-{item.stop}"

    def item_cost(self, item, cfg: CompositeConfig) -> float:
        item = planning.Item(*item)
        return float((item.stop - item.start) * (1 + len(item.task_b) * len(item.methods)))

    def process(self, item, ctx: ItemContext) -> ItemResult:
        item = planning.Item(*item)
        t0 = time.process_time()
        records, mcap = run_item(item, ctx.cfg, ctx.upstream, ctx.out_dir)
        cpu = time.process_time() - t0
        key = self.item_key(item, ctx.index)
        rollouts = sum(not r.get("copied", False) for r in records)  # simulated ones
        return ItemResult(
            key,
            True,
            None,
            {"rollouts": rollouts, "cpu_s": round(cpu, 3)},
            payload={"records": records, "mcap": mcap},
        )

    def write_shard(self, results: Sequence[ItemResult], ctx: ShardContext) -> ShardOutput:
        cfg: CompositeConfig = ctx.cfg
        records = [r for res in results for r in res.payload["records"]]
        (ctx.out_dir / "rollouts.csv").write_text(csv_text(records))
        mcap = [m for res in results for m in res.payload["mcap"]]
        cpu = sum(float((r.record or {}).get("cpu_s", 0.0)) for r in results)
        rollouts = sum(int((r.record or {}).get("rollouts", 0)) for r in results)
        counts = {"rollouts": len(records), "mcap": len(mcap)}
        summary = {
            "records": records,
            "mcap": mcap,
            "standalone": standalone_rates(ctx.upstream),
            "settings": _settings(cfg, ctx.upstream),
        }
        return ShardOutput(counts, summary, {"cpu_s": round(cpu, 3), "rollouts": rollouts})

    def gather(
        self,
        shard_dirs: Sequence[Path],
        cfg: CompositeConfig,
        upstream: Mapping,
        out_dir: Path,
        repo_root: Path | None = None,
    ) -> Mapping[str, Any]:
        """table.md, metrics.json, rollouts.csv and plots over every shard's rollouts."""
        records = []
        for d in shard_dirs:
            records.extend(
                json.loads((Path(d) / "manifest.json").read_text())["summary"]["records"]
            )
        metrics = compute(records, standalone_rates(upstream), _settings(cfg, upstream))
        write_outputs(metrics, records, Path(out_dir))
        return {"rollouts": len(records), "targets": metrics["targets"]}

    def metrics(self, summaries: Sequence[Mapping[str, Any]]) -> Mapping[str, Any]:
        records = [r for s in summaries for r in s.get("records", [])]
        if not records:
            return {}
        first = summaries[0]
        return headline(compute(records, first["standalone"], first["settings"]))

    def timing_metrics(self, timings: Sequence[Mapping[str, Any]]) -> Mapping[str, Any]:
        """CPU seconds per rollout (one row of one pair), over the shards."""
        cpu = sum(float(t.get("cpu_s", 0.0)) for t in timings)
        n = sum(int(t.get("rollouts", 0)) for t in timings)
        return {
            "timing": {
                "cpu_s": round(cpu, 2),
                "cpu_s_per_rollout": round(cpu / n, 4) if n else None,
            }
        }


_VIEWS = {
    "measured": "as measured",
    "commanded": "at its own last targets, from the open pose",
}


_KIND_NAMES = {
    "task_b": "Task-B residuals",
    "fullres": label("fullres"),
    "task_b_nofinger": f"{label('no_finger')}'s Task-B residuals",
}


def budget_line(compose_cfg: Any, stab_cfg: Any) -> str:
    """The PPO budget of every residual the rows use, in environment steps: the stabilizers
    (one per Task-A skill) and per kind of pair residual, with ``compose.budget_scale``'s
    exceptions by Task-B skill."""
    parts = [f"stabilizers {stab_cfg.ppo.total_steps:,} each"]
    for kind in compose_cfg.kinds:
        part = f"{_KIND_NAMES[kind]} {compose_cfg.ppo(kind).total_steps:,}"
        scaled = [
            f"{b}: {compose_cfg.ppo(kind, b).total_steps:,}"
            for b in compose_cfg.task_b
            if b in compose_cfg.budget_scale
        ]
        parts.append(part + (f" ({', '.join(scaled)})" if scaled else ""))
    return "PPO budget per residual [environment steps]: " + "; ".join(parts) + "."


def _settings(cfg: CompositeConfig, upstream: Mapping) -> dict[str, Any]:
    compose_cfg = upstream["compose"].config
    stab_cfg = upstream["stabilize"].config
    return {
        "seeds": cfg.seeds,
        "rollouts_per_seed": cfg.rollouts_per_seed,
        "methods": list(cfg.methods),
        "selector_methods": list(cfg.selectors.methods),
        "training": (
            f"Residuals of one training seed (compose.seed={compose_cfg.seed}): no spread over "
            "training seeds. In the masked rows the frozen Task-B policy reads the preserved "
            f"fingers {_VIEWS[compose_cfg.env.task_b_view]} (compose.env.task_b_view). "
            + budget_line(compose_cfg, stab_cfg)
        ),
    }
