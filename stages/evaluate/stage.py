"""The evaluate stage: closed-loop relocation in MuJoCo on objects held out from training.

Work items are rollouts ``(method, friction, yaw bin, episode)`` (:mod:`.tasks`). The task of a
(friction, bin, episode) cell, its object, distance bin and goal, comes from ``(seed, task
index)`` in the ``evaluate.*`` seed streams and is the same for every method, so methods are
compared on identical tasks. The objects are ``decompose.split``'s ``evaluate.split`` part.
After the grid come the condition rollouts (heavy objects, tactile noise) on the grid's own
tasks (:mod:`.conditions`); the grid's records and files do not change with them.
What each method places and plans with: :mod:`.methods`; the per-rollout setup: :mod:`.episode`.

Shard layout::

    metrics.json        aggregated success rates, errors, completion times, re-plan latency,
                        the issue's targets checked on the measured numbers
    table.md            the paper-style success tables, the per-object ablation table with the
                        heavy variants, the tactile-noise curve (:mod:`.condition_report`)
    plots/success.csv   method, cell, success_rate (``dvc plots``)
    plots/tactile_noise.csv   sigma, one success-rate column per noise method (``dvc plots``)
    rollouts.csv        one row per rollout of the grid
    conditions.csv      one row per condition rollout (heavy, tactile noise: :mod:`.conditions`)
    mcap/<method>-bin<b>-<j>.mcap   sample rollouts (friction A) for Foxglove
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.registry import (
    ItemContext,
    ItemResult,
    ShardContext,
    ShardOutput,
    Stage,
    register,
)
from stages.decompose.reader import object_dirs
from stages.evaluate import condition_report, conditions, methods, tasks
from stages.evaluate.config import EvaluateConfig
from stages.evaluate.diagnose import (
    failure_breakdown,
    failure_mode,
    placement_report,
    rollout_diagnostics,
    rollout_record,
)
from stages.evaluate.episode import episode, hand_and_planner
from stages.evaluate.report import aggregate, markdown_table, plot_rows, write_csv
from stages.relocation.harness import EvaluationError, Rollout
from stages.sim.mcap.episode import write_episode_mcap
from stages.train.reader import model_dirs

__all__ = ["Evaluate"]


@register
class Evaluate(Stage):
    name = "evaluate"
    summary = "closed-loop relocation on held-out objects: DexMove vs baselines and ablations"
    config = EvaluateConfig
    inputs = ("decompose", "contacts", "synthesize", "train")
    outputs = (
        "metrics.json, table.md, plots/success.csv, plots/tactile_noise.csv, rollouts.csv, "
        "conditions.csv, mcap/*.mcap"
    )
    timing_files = ("table.md",)  # its Plan [ms] column is wall clock

    def plan(self, cfg: EvaluateConfig, upstream: Mapping, repo_root: Path) -> list[tasks.Item]:
        train_cfg = upstream["train"].config
        dirs = upstream["decompose"].shard_dirs
        split = upstream["decompose"].config.split
        evaluated = tasks.evaluated_objects(cfg, split, dirs, object_dirs(dirs))
        have = model_dirs(upstream["train"].shard_dirs)
        need = [m for m in methods.required_models(cfg.methods) if m not in have]
        if need:
            raise EvaluationError(
                f"the train artifact lacks model(s) {need} for methods {list(cfg.methods)}; "
                f"it holds {sorted(have)} (add them to train.models)"
            )
        if (
            cfg.contact_samples > 1
            and "contact" in have
            and any(methods.spec(m).placement == "learned" for m in cfg.methods)
        ):
            saved = json.loads((have["contact"] / "config.json").read_text())["config"]
            if not saved.get("score_weight", 0.0) > 0:
                raise EvaluationError(
                    f"evaluate.contact_samples={cfg.contact_samples} needs a contact policy "
                    "trained with a learned score (train.contact.score_weight > 0); this one "
                    "has none (valid here: contact_samples 1)"
                )
        if cfg.replan_every > train_cfg.future:
            raise EvaluationError(
                f"evaluate.replan_every={cfg.replan_every} exceeds the action chunk "
                f"train.future={train_cfg.future}"
            )
        if any(s != 0 for s in cfg.tactile_noise) and cfg.noise_run and "tafonet" not in have:
            raise EvaluationError(
                f"evaluate.tactile_noise={list(cfg.tactile_noise)} needs the tafonet model (its "
                f"normalizers give the noise's unit); the train artifact holds {sorted(have)}"
            )
        return tasks.plan_items(cfg, evaluated) + conditions.condition_items(cfg, evaluated)

    def process(self, item: tuple, ctx: ItemContext) -> ItemResult:
        item = tasks.Item(*item)
        method, fric, b, j = item.method, item.friction, item.bin, item.episode
        cfg: EvaluateConfig = ctx.cfg
        ep = episode(item, cfg, ctx.upstream)
        hand, planner = hand_and_planner(method, ep, cfg, ctx.upstream)
        planner = conditions.noisy_planner(planner, item, cfg, ep.models)
        condition = bool(conditions.condition_suffix(item))
        placement = placement_report(ep.sim, hand, ep.task.goal)
        spec = tasks.task_spec(cfg, ep.task.start, ep.task.goal)
        result = Rollout(ep.sim, spec).run(ep.task, hand, planner)
        rest_quat = ep.sim.scene.object_rest_pose[3:]
        diag = rollout_diagnostics(result, ep.task, ep.fps, rest_quat)
        record = {
            "method": method,
            "friction": fric,
            "friction_value": ep.friction,
            "bin": b,
            "episode": j,
            "distance_bin": item.distance_bin,
            "goal_distance": round(float(np.hypot(*(ep.task.goal[:2] - ep.task.start[:2]))), 5),
            "time_limit": round(spec.max_time, 4),
            **rollout_record(ep.task, result, placement, diag),
            "failure": failure_mode(result, placement, diag, cfg),
        }
        if condition:  # the grid's records keep their fields
            record.update(mass_scale=item.mass_scale, tactile_noise=item.tactile_noise)
        elif method in cfg.mcap_methods and fric == "A" and j < cfg.mcap_per_cell:
            path = ctx.out_dir / "mcap" / f"{method}-bin{b}-{j}.mcap"
            meta = {k: str(v) for k, v in record.items()}
            write_episode_mcap(path, ep.sim.scene, result.frames, ep.fps, meta)
        plan_ms = [round(1000 * t, 3) for t in result.plan_times]  # wall clock: timings only
        key = f"{method}/{fric}/{b}/{j}{conditions.condition_suffix(item)}"
        return ItemResult(key, True, None, {"plan_ms": plan_ms}, record)

    def write_shard(self, results: Sequence[ItemResult], ctx: ShardContext) -> ShardOutput:
        cfg: EvaluateConfig = ctx.cfg
        grid = [r for r in results if not conditions.is_condition(r.payload)]
        records = [r.payload for r in grid]
        cond = [r.payload for r in results if conditions.is_condition(r.payload)]
        plan_ms = [list((r.record or {}).get("plan_ms", [])) for r in grid]
        settings = condition_report.settings(cfg)
        figures = condition_report.condition_metrics(records, cond, settings)
        metrics = aggregate(records, cfg.methods, cfg.yaw_bins, cfg.distance_bins)
        for v in metrics["methods"].values():  # latency: wall clock, not content
            for key in ("plan_ms_mean", "plan_ms_p95"):
                v.pop(key, None)
        metrics["failures"] = failure_breakdown(records)
        metrics["objects"] = sorted({str(r["object_id"]) for r in records})
        metrics["split"] = cfg.split
        metrics["conditions"] = figures
        out = ctx.out_dir
        (out / "metrics.json").write_text(json.dumps(metrics, indent=2, sort_keys=True))
        timed = [{**r, "plan_ms": p} for r, p in zip(records, plan_ms, strict=True)]
        timed_metrics = aggregate(timed, cfg.methods, cfg.yaw_bins, cfg.distance_bins)
        table = {**metrics, **timed_metrics}  # a timing file
        notes = methods.method_notes(cfg.methods)
        (out / "table.md").write_text(
            markdown_table(table, cfg.yaw_bins, notes)
            + condition_report.ablation_markdown(figures, settings)
            + condition_report.noise_markdown(figures, settings)
        )
        (out / "plots").mkdir(exist_ok=True)
        write_csv(out / "plots" / "success.csv", plot_rows(metrics))
        write_csv(
            out / "plots" / "tactile_noise.csv", condition_report.noise_plot_rows(figures, settings)
        )
        drop = ("plan_ms", "goal")
        write_csv(
            out / "rollouts.csv", [{k: v for k, v in r.items() if k not in drop} for r in records]
        )
        write_csv(
            out / "conditions.csv", [{k: v for k, v in r.items() if k not in drop} for r in cond]
        )
        counts = {
            "rollouts": len(records),
            "condition_rollouts": len(cond),
            "successes": sum(r["success"] for r in records),
            "mcap": len(list((out / "mcap").glob("*.mcap"))) if (out / "mcap").exists() else 0,
        }
        summary = {
            "records": records,
            "methods": list(cfg.methods),
            "yaw_bins": list(cfg.yaw_bins),
            "distance_bins": list(cfg.distance_bins),
            "split": cfg.split,
            "conditions": {"records": cond, "settings": settings},
        }
        by_method: dict[str, list[float]] = {}
        for r, p in zip(records, plan_ms, strict=True):
            by_method.setdefault(r["method"], []).extend(p)
        return ShardOutput(counts, summary, {"plan_ms": by_method})

    def timing_metrics(self, timings: Sequence[Mapping[str, Any]]) -> Mapping[str, Any]:
        """Re-plan latency per method (p95 [ms]) and its target, from the shards' timings."""
        plan: dict[str, list[float]] = {}
        for t in timings:
            for m, ms in t.get("plan_ms", {}).items():
                plan.setdefault(m, []).extend(ms)
        out: dict[str, Any] = {
            m: {"plan_ms_p95": float(np.percentile(ms, 95)) if ms else None}
            for m, ms in plan.items()
        }
        p95 = out.get("closed_loop", {}).get("plan_ms_p95")
        if p95 is not None:
            out["targets"] = {"replan_10hz_one_core": p95 < 100.0}
        return out

    def metrics(self, summaries: Sequence[Mapping[str, Any]]) -> Mapping[str, Any]:
        records = [r for s in summaries for r in s.get("records", [])]
        if not summaries or not records:
            return {}
        first = summaries[0]
        metrics = aggregate(
            records, first["methods"], first["yaw_bins"], first.get("distance_bins", ())
        )
        keys = (
            "success_rate",
            "success_ci95",
            "success_rate_A",
            "success_rate_B",
            "completion_time_s",
        )
        out: dict[str, Any] = {m: {k: v[k] for k in keys} for m, v in metrics["methods"].items()}
        out["targets"] = metrics["targets"]
        for m, v in metrics["methods"].items():
            out[m]["objects"] = {o: c["success_rate"] for o, c in v["objects"].items()}
            out[m]["completion_time_by_distance_s"] = {
                d: c["completion_time_s"] for d, c in v["distance"].items()
            }
        out["objects"] = sorted({str(r["object_id"]) for r in records})
        out["split"] = first.get("split")
        out["failures"] = {m: v["modes"] for m, v in failure_breakdown(records).items()}
        settings = first.get("conditions", {}).get("settings")
        if settings is not None:
            cond = [r for s in summaries for r in s.get("conditions", {}).get("records", [])]
            figures = condition_report.condition_metrics(records, cond, settings)
            out["heavy"] = {  # rates; not-run cells left out
                m: {c: v["success_rate"] for c, v in row.items() if v["episodes"]}
                for m, row in figures["heavy"].items()
            }
            out["tactile_noise"] = {
                m: {x: c["success_rate"] for x, c in v["sigma"].items()}
                for m, v in figures["tactile_noise"].items()
            }
            out["targets"] = {**out["targets"], **figures["targets"]}
        return out
