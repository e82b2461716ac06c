"""The train stage: TaFo-Net (and its ablations), DexMove-Policy and the contact policy.

Work items are model names (``train.models``); each trains one network in its own worker, so
with ``num_shards = len(models)`` every DVC sub-stage trains one model. A model is a pure
function of (params, seed, upstream artifacts, torch thread count).

Shard layout::

    models/<name>/config.json, model.pt   checkpoint: JSON config + state dict (normalization
                                          statistics are buffers of the state dict)
    plots/<name>_loss.csv                 loss curve (step, loss, lr) for ``dvc plots``
    metrics.json                          final metrics of the shard's models

Resume: the :class:`~stages.policies.Trainer` checkpoints every ``checkpoint_every`` steps into
``<data>/.cache/train/code/<code>/resume/<key>/<name>/`` (outside the artifact), keyed by the
stage's code version, the model and training configs and the upstream artifact ids; a rerun
after a crash continues from the last checkpoint and ends with the same weights as an
uninterrupted run. A forecast variant (``FORECAST_VARIANTS``) trains its TaFo-Net first, as
that model's own work item does, under ``resume/<key>/<tafonet>.for-<variant>/``
(:func:`forecaster`). The scripted demonstrations (DexMove-Policy's and TaFo-Net's) are computed
once per key into ``<data>/.cache/train/code/<code>/demos/`` and shared by the shards
(:func:`~stages.train.demos.dexmove_demos`); a code change never reuses either.
"""

from __future__ import annotations

import json
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from pipeline.registry import ItemContext, ItemResult, ShardContext, ShardOutput, Stage, register
from stages.train.config import TrainStageConfig
from stages.train.fitting import (  # noqa: F401  (_resume_key: the tests' re-export)
    MODELS_DIR,
    PLOTS_DIR,
    _resume_key,
    build_model,
    forecaster,
    loss_curve,
    model_arrays,
    scene_wrist_origin,
    train_config,
    train_model,
)
from stages.train.reader import object_split

__all__ = [
    "MODELS_DIR",
    "PLOTS_DIR",
    "Train",
    "build_model",
    "forecaster",
    "model_arrays",
    "scene_wrist_origin",
    "train_config",
]


@register
class Train(Stage):
    name = "train"
    summary = "TaFo-Net (+ ablations), DexMove-Policy, contact policy -> checkpoints + curves"
    config = TrainStageConfig
    inputs = ("decompose", "contacts", "synthesize")
    outputs = "models/<model>/{config.json,model.pt}, plots/<model>_loss.csv, metrics.json"
    uses_cache = True

    def plan(self, cfg: TrainStageConfig, upstream: Mapping, repo_root: Path) -> list[str]:
        dec = upstream["decompose"]
        object_split(dec.config.split, dec.shard_dirs)  # SplitError on an overlap
        return list(cfg.models)

    def item_cost(self, item: str, cfg: TrainStageConfig) -> float:
        """Training samples drawn (steps x batch size): the runner trains the costliest
        models first when the shards run side by side."""
        tc = train_config(item, cfg)
        return float(tc.steps * tc.batch_size)

    def resources(self, cfg: TrainStageConfig) -> Mapping[str, float]:
        """A model trains on ``threads`` torch threads: as many CPUs on a cluster."""
        return {"CPU": float(cfg.threads)}

    def process(self, item: str, ctx: ItemContext) -> ItemResult:
        cache = ctx.cache_dir
        if cache is not None and ctx.stage_code:  # entries of other code are never reused
            cache = cache / "code" / ctx.stage_code[:16]
        t0 = time.perf_counter()
        metrics = train_model(item, ctx.cfg, ctx.upstream, ctx.out_dir, cache)
        seconds = round(time.perf_counter() - t0, 3)  # wall clock: events and timings only
        return ItemResult(item, True, None, {**metrics, "train_time_s": seconds}, metrics)

    def write_shard(self, results: Sequence[ItemResult], ctx: ShardContext) -> ShardOutput:
        models = {r.key: r.payload for r in results}
        (ctx.out_dir / "metrics.json").write_text(json.dumps(models, indent=2, sort_keys=True))
        counts = {"models": len(models), "samples": sum(m["samples"] for m in models.values())}
        timings = {"train_time_s": {r.key: (r.record or {}).get("train_time_s") for r in results}}
        return ShardOutput(counts, {"models": models}, timings)

    def metrics(self, summaries: Sequence[Mapping[str, Any]]) -> Mapping[str, Any]:
        out: dict[str, Any] = {}
        for s in summaries:
            for name, m in s.get("models", {}).items():
                out[name] = {k: m[k] for k in ("final_loss", "first_loss", "steps", "samples")}
        return {"models": out}
