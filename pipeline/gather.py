"""The gather step: stage-level outputs and metrics from every verified shard of a stage."""

from __future__ import annotations

import shutil
from pathlib import Path

from pipeline import artifacts
from pipeline.errors import DexforgeError, InputError
from pipeline.locks import shard_lock
from pipeline.registry import Stage, get_stage, upstream_closure
from pipeline.upstream import (
    GATHERED,
    load_configs,
    load_upstream,
    stage_instance,
    stage_params_hash,
)

__all__ = ["gather_stage", "write_metrics"]


def gather_stage(spec) -> Path | None:  # spec: pipeline.runner.RunSpec
    """Verifies every shard of a stage (as a downstream stage would), runs the stage's
    ``gather`` into ``data/<stage>/gathered/`` and writes its metrics; returns the gathered dir.
    """
    stage_cls = get_stage(spec.stage)
    stage = stage_instance(stage_cls)
    names = upstream_closure(spec.stage)
    configs = load_configs(spec.sections, names)
    cfg = configs[spec.stage]
    own_hash = stage_params_hash(spec.stage, configs)
    view = load_upstream(spec.stage, cfg, spec.data_root, own_hash, check_gathered=False)
    upstream = {
        dep: load_upstream(dep, configs[dep], spec.data_root, stage_params_hash(dep, configs))
        for dep in stage_cls.reads(cfg)
    }
    stage_root = spec.data_root / spec.stage
    with shard_lock(spec.data_root, spec.stage, GATHERED):
        final = _gather_locked(stage, spec, cfg, own_hash, view, upstream, stage_root)
    if spec.metrics_dir is not None:
        write_metrics(stage, spec.metrics_dir, stage_root, len(view.shard_dirs))
    return final


def _gather_locked(stage, spec, cfg, own_hash, view, upstream, stage_root) -> Path | None:
    final: Path | None = stage_root / GATHERED
    _drop_stale_gathered(stage_root / GATHERED, view.manifests)
    tmp = artifacts.new_temp_dir(stage_root, GATHERED)
    try:
        summary = stage.gather(view.shard_dirs, cfg, upstream, tmp, repo_root=spec.repo_root)
        if summary is None:
            shutil.rmtree(tmp, ignore_errors=True)
            final = None
        else:
            artifacts.write_manifest(
                tmp,
                stage=spec.stage,
                shard={"index": -1, "count": len(view.shard_dirs)},
                kind="gather",
                params_hash=own_hash,
                upstream=[
                    {
                        "stage": spec.stage,
                        "shard": m["shard"]["index"],
                        "artifact_id": m["artifact_id"],
                    }
                    for m in view.manifests
                ],
                counts={},
                summary=dict(summary),
            )
            artifacts.publish_dir(tmp, stage_root / GATHERED)
    except BaseException as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        # the previous gathered output belongs to other shards: never leave it looking valid
        _drop_stale_gathered(stage_root / GATHERED, view.manifests)
        if isinstance(exc, ValueError) and not isinstance(exc, DexforgeError):
            raise InputError(f"{spec.stage} gather: {exc}") from exc
        raise
    return final


def _drop_stale_gathered(gathered: Path, manifests) -> None:
    """Removes a ``gathered/`` made from other shards than those present, so a gather that
    fails leaves none that belongs to earlier shards (one of these shards stays)."""
    if not gathered.exists():
        return
    try:
        ids = [u["artifact_id"] for u in artifacts.read_manifest(gathered).get("upstream", [])]
    except DexforgeError:
        ids = None
    if ids != [m["artifact_id"] for m in manifests]:
        artifacts.remove_dir(gathered)


def write_metrics(stage: Stage, metrics_dir: Path, stage_root: Path, n_shards: int) -> None:
    manifests = [
        artifacts.read_manifest(stage_root / artifacts.shard_dir_name(k)) for k in range(n_shards)
    ]
    metrics = dict(stage.metrics([m.get("summary", {}) for m in manifests]))
    timed = stage.timing_metrics([m.get("timings", {}).get("stage", {}) for m in manifests])
    metrics = _merge(metrics, timed)
    totals: dict[str, int] = {}
    for m in manifests:
        for key, val in m.get("counts", {}).items():
            if isinstance(val, int):
                totals[key] = totals.get(key, 0) + val
    metrics = {"counts": totals, **metrics}
    artifacts.write_json_atomic(metrics_dir / f"{stage.name}.json", metrics)


def _merge(base: dict, over) -> dict:
    """``base`` with ``over`` merged in, nested mappings key by key."""
    out = dict(base)
    for key, value in dict(over).items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out
