"""One residual's training as a stage work item, shared by the stabilize stage (the Task-A
stabilizers) and the compose stage (the Task-B and FullRes. residuals).

:func:`train_item` trains the residual of a :class:`ResidualItem` with rsl-rl's PPO
(:mod:`stages.compose.ppo`) and writes ``residuals/<name>/`` under the shard::

    residuals/<name>/residual.pt, residual.json   the policy (stages.compose.residual)
    residuals/<name>/curves.csv                    learning curves, one row per PPO iteration
    residuals/<name>/tb/events.out.tfevents.dexforge   the same curves as TensorBoard events
    residuals/<name>/summary.json                  final return and success, steps trained

Resume: a run's checkpoints live in the stage's cache (``data/.cache/<stage>/runs/<key>``,
``key`` over the item, its settings, the code and the upstream artifact ids it is a function
of: :func:`run_key`), so a killed ``dvc repro`` continues every unfinished residual from its
last checkpoint and ends with the same bytes (tests/stages/compose/test_ppo.py); a finished
residual is kept in the content cache and restored, not retrained, when only its shard must be
rebuilt (keyed alike: a change of the settings, the code or an upstream artifact trains anew).
"""

from __future__ import annotations

import hashlib
import json
import shutil
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple

from pipeline.config import config_to_dict
from pipeline.registry import ItemContext, ItemResult, ShardContext, ShardOutput
from stages.compose.envs import EnvSource, env_meta, make_residual_env
from stages.compose.names import RESIDUALS_DIR, SUMMARY_FILE, residual_name
from stages.compose.ppo import PPOParams, finish, train
from stages.compose.residual import load_residual, save_residual

__all__ = ["ResidualItem", "ResidualStage", "run_key", "summary_of", "train_item"]

STABILIZE = "stabilize"
"""The stage whose stabilizers a Task-B item runs alongside (its artifact id keys such items)."""


class ResidualItem(NamedTuple):
    """One residual to train: its kind, its skills, what its environment is built from and
    the stabilizer that runs alongside (a directory of the stabilize artifact; None: none)."""

    kind: str
    task_a: str
    task_b: str | None
    source: EnvSource
    stabilizer: Path | None = None

    @property
    def name(self) -> str:
        return residual_name(self.kind, self.task_a, self.task_b)


def summary_of(rows: list[dict[str, Any]], steps: int) -> dict[str, Any]:
    """A run's final figures from its learning curves."""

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


def run_key(item: ResidualItem, ctx: ItemContext, ppo: PPOParams, env: Mapping[str, Any]) -> str:
    """The cache key of an item's run: the item, its PPO and environment settings, its seed,
    the code and the upstream artifact ids (the stabilize artifact's only where the item runs a
    stabilizer: FullRes. and q_hold items do not depend on it)."""
    ids = {
        name: [m.get("artifact_id") for m in view.manifests]
        for name, view in sorted(ctx.upstream.items())
        if name != STABILIZE or item.stabilizer is not None
    }
    blob = {
        "item": [item.kind, item.task_a, item.task_b],
        "ppo": config_to_dict(ppo),
        "env": dict(env),
        "pairs": list(item.source.stabilizer_pairs),
        "stabilizer": None if item.stabilizer is None else item.stabilizer.name,
        "seed": ctx.seed,
        "code": ctx.stage_code,
        "upstream": ids,
    }
    text = json.dumps(blob, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:24]


def train_item(
    item: ResidualItem,
    ctx: ItemContext,
    ppo: PPOParams,
    recorded_env: Mapping[str, Any],
    make_env: Callable[..., Any] = make_residual_env,
) -> ItemResult:
    """Trains (or restores from the cache) the residual of ``item`` into the shard.

    Args:
        item: the residual.
        ctx: the worker's context (seed, shard directory, cache, upstream views).
        ppo: its PPO settings.
        recorded_env: the settings recorded as ``env`` in the residual's meta and keyed on.
        make_env: ``make_env(kind, source, num_envs, stabilizer=...)`` (the stage module's).
    """
    key = run_key(item, ctx, ppo, recorded_env)
    dest = ctx.out_dir / RESIDUALS_DIR / item.name
    timings: dict[str, Any] = {}
    if not ctx.restore(key, dest):
        scratch = ctx.cache_dir or ctx.out_dir.parent / f".{ctx.out_dir.name}-runs"
        run_dir = Path(scratch) / "runs" / key
        stabilizer = None if item.stabilizer is None else load_residual(item.stabilizer)
        built: list[Any] = []

        def make() -> Any:
            built.append(make_env(item.kind, item.source, ppo.num_envs, stabilizer=stabilizer))
            return built[-1]

        result = train(make, ppo, ctx.seed, run_dir)
        dest.mkdir(parents=True, exist_ok=True)
        names = {"kind": item.kind, "task_a": item.task_a, "task_b": item.task_b}
        meta = {**names, **env_meta(built[0]), "env": dict(recorded_env)}
        if item.stabilizer is not None:
            meta["stabilizer"] = item.stabilizer.name
        save_residual(dest, result.actor_state, ppo, result.obs_dim, result.act_dim, meta)
        finish(result, dest)
        summary = {**names, **summary_of(result.rows, ppo.total_steps)}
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


class ResidualStage:
    """The shard, metrics and scheduling methods of a stage whose items are
    :class:`ResidualItem` trained by :func:`train_item` (mixed in before ``Stage``)."""

    def item_key(self, item: ResidualItem, index: int) -> str:
        return item.name

    def ppo_of(self, cfg: Any, item: ResidualItem) -> PPOParams:
        """The PPO settings of residual ``item`` under ``cfg``."""
        return cfg.ppo(item.kind, item.task_b)

    def item_cost(self, item: ResidualItem, cfg: Any) -> float:
        return float(self.ppo_of(cfg, item).total_steps)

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
