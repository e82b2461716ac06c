"""The compose stage: DexCompose's residual policies, trained with rsl-rl's PPO, one work item
per residual.

Items (:meth:`Compose.plan`, global order): per kind of ``compose.kinds`` in
:data:`~stages.compose.config.KINDS` order, the Task-A stabilizers (one per ``task_a`` skill),
the masked Task-B residuals and the FullRes. residuals (every action dimension, no masks: the
paper's FullRes. baseline; one per pair each), and for the −Finger row (mask 11111) its
stabilizers and wrist-only Task-B residuals. With ``num_shards`` = the item count every shard
trains one. Each item is a pure function of (params, seed, item index, upstream
artifacts): its seed is ``item_seed(seed, index)``. Shard layout::

    residuals/<name>/residual.pt, residual.json   the policy (stages.compose.residual)
    residuals/<name>/curves.csv                    learning curves, one row per PPO iteration
    residuals/<name>/tb/events.out.tfevents.dexforge   the same curves as TensorBoard events
    residuals/<name>/summary.json                  final return and success, steps trained

with ``<name>`` ``<kind>__<TaskA>`` (stabilizers) or ``<kind>__<TaskA>__<TaskB>``
(:func:`stages.compose.reader.residual_name`). A Task-B residual trains with the pair's
Task-A side holding ``q_hold`` (no stabilizer): the pipeline runs a stage's items
independently (every shard a function of its own index), so a Task-B item cannot read a
stabilizer another item of the same stage trains (stages.compose.envs; docs/experiments.md,
"compose").

Resume: a run's checkpoints live in the stage's cache (``data/.cache/compose/runs/<key>``,
``key`` over the item, its settings, the code and the upstream artifact ids), so a killed
``dvc repro`` continues every unfinished residual from its last checkpoint and ends with the
same bytes (tests/stages/compose/test_ppo.py); a finished residual is kept in the content
cache and restored, not retrained, when only its shard must be rebuilt (keyed alike: a change
of the settings, the code or an upstream artifact trains anew).
"""

from __future__ import annotations

import hashlib
import json
import shutil
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple

from pipeline.config import config_to_dict
from pipeline.registry import ItemContext, ItemResult, ShardContext, ShardOutput, Stage, register
from stages.compose.config import KINDS, PER_SKILL, ComposeConfig
from stages.compose.envs import EnvSource, env_meta, env_source, make_residual_env
from stages.compose.ppo import finish, train
from stages.compose.reader import RESIDUALS_DIR, SUMMARY_FILE, residual_name
from stages.compose.residual import save_residual

__all__ = ["Compose", "ResidualItem"]


class ResidualItem(NamedTuple):
    """One residual to train: its kind, its skills and what its environment is built from."""

    kind: str
    task_a: str
    task_b: str | None
    source: EnvSource

    @property
    def name(self) -> str:
        return residual_name(self.kind, self.task_a, self.task_b)


def _summary(rows: list[dict[str, Any]], steps: int) -> dict[str, Any]:
    def last(col: str) -> float | None:
        vals = [r[col] for r in rows if r.get(col) is not None]
        return round(float(vals[-1]), 6) if vals else None

    returns = [r["mean_return"] for r in rows if r.get("mean_return") is not None]
    return {
        "iterations": len(rows),
        "env_steps": steps,
        "first_return": round(float(returns[0]), 6) if returns else None,
        "final_return": last("mean_return"),
        "final_success": last("success"),
        "final_episode_length": last("mean_episode_length"),
        "final_action_std": last("action_std"),
    }


@register
class Compose(Stage):
    name = "compose"
    summary = "DexCompose's residuals with rsl-rl PPO: Task-A stabilizers, Task-B and FullRes."
    config = ComposeConfig
    inputs = ("decompose", "contacts", "held_states", "held_policy", "release", "primitives")
    outputs = "residuals/<name>/: residual.pt, residual.json, curves.csv, tb/, summary.json"
    uses_cache = True

    def plan(self, cfg: ComposeConfig, upstream: Mapping, repo_root: Path) -> list[ResidualItem]:
        def source(kind: str, a: str, b: str | None) -> EnvSource:
            return env_source(kind, a, b, cfg.task_b, upstream, cfg.env)

        items: list[ResidualItem] = []
        for kind in (k for k in KINDS if k in cfg.kinds):
            if kind in PER_SKILL:
                items += [ResidualItem(kind, a, None, source(kind, a, None)) for a in cfg.task_a]
            else:
                items += [
                    ResidualItem(kind, a, b, source(kind, a, b))
                    for a in cfg.task_a
                    for b in cfg.task_b
                ]
        return items

    def item_key(self, item: ResidualItem, index: int) -> str:
        return item.name

    def item_cost(self, item: ResidualItem, cfg: ComposeConfig) -> float:
        return float(cfg.ppo(item.kind).total_steps)

    def _run_key(self, item: ResidualItem, ctx: ItemContext) -> str:
        ids = {
            name: [m.get("artifact_id") for m in view.manifests]
            for name, view in sorted(ctx.upstream.items())
        }
        blob = {
            "item": [item.kind, item.task_a, item.task_b],
            "ppo": config_to_dict(ctx.cfg.ppo(item.kind)),
            "env": config_to_dict(ctx.cfg.env),
            "pairs": list(getattr(item.source, "stabilizer_pairs", ())),
            "seed": ctx.seed,
            "code": ctx.stage_code,
            "upstream": ids,
        }
        text = json.dumps(blob, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:24]

    def process(self, item: ResidualItem, ctx: ItemContext) -> ItemResult:
        ppo = ctx.cfg.ppo(item.kind)
        key = self._run_key(item, ctx)
        dest = ctx.out_dir / RESIDUALS_DIR / item.name
        timings: dict[str, Any] = {}
        if not ctx.restore(key, dest):
            scratch = ctx.cache_dir or ctx.out_dir.parent / f".{ctx.out_dir.name}-runs"
            run_dir = Path(scratch) / "runs" / key
            built: list[Any] = []

            def make() -> Any:
                built.append(make_residual_env(item.kind, item.source, ppo.num_envs))
                return built[-1]

            result = train(make, ppo, ctx.seed, run_dir)
            dest.mkdir(parents=True, exist_ok=True)
            names = {"kind": item.kind, "task_a": item.task_a, "task_b": item.task_b}
            meta = {**names, **env_meta(built[0]), "env": config_to_dict(ctx.cfg.env)}
            save_residual(dest, result.actor_state, ppo, result.obs_dim, result.act_dim, meta)
            finish(result, dest)
            summary = {**names, **_summary(result.rows, ppo.total_steps)}
            (dest / SUMMARY_FILE).write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n")
            ctx.remember(key, dest)
            shutil.rmtree(run_dir, ignore_errors=True)
            timings = {
                "wall_s": round(result.wall_s, 2),
                "cpu_s": round(result.cpu_s, 2),
                "resumed_from": result.resumed_from,
            }
        summary = json.loads((dest / SUMMARY_FILE).read_text())
        return ItemResult(item.name, True, None, summary, payload={"timings": timings})

    def write_shard(self, results: Sequence[ItemResult], ctx: ShardContext) -> ShardOutput:
        residuals = {r.key: dict(r.record) for r in results}
        counts = {"residuals": len(results)}
        timings = {r.key: r.payload["timings"] for r in results if r.payload["timings"]}
        return ShardOutput(counts, {"residuals": residuals}, {"train": timings})

    def metrics(self, summaries: Sequence[Mapping[str, Any]]) -> Mapping[str, Any]:
        out: dict[str, Any] = {}
        for s in summaries:
            for name, r in s.get("residuals", {}).items():
                out[name] = {k: r[k] for k in ("final_return", "final_success", "env_steps")}
        return out

    def timing_metrics(self, timings: Sequence[Mapping[str, Any]]) -> Mapping[str, Any]:
        out: dict[str, Any] = {}
        for t in timings:
            for name, v in t.get("train", {}).items():
                out.setdefault(name, {})["train_wall_s"] = v["wall_s"]
        return out
