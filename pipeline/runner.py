"""Runs a stage: plan, slice into shards, execute items, publish shards atomically.

A shard is skipped when its published manifest verifies and records the same parameter hash
and upstream artifact ids as this run would (resume after a crash or kill); ``force`` redoes it.
"""

from __future__ import annotations

import shutil
import time
from collections.abc import Mapping
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

from pipeline import artifacts
from pipeline.config import config_to_dict
from pipeline.errors import ArtifactError, DexforgeError, InputError, UsageError
from pipeline.executors import Executor, SerialExecutor
from pipeline.failures import failure_entries
from pipeline.gather import gather_stage
from pipeline.locks import shard_lock
from pipeline.logging import info
from pipeline.registry import (
    UpstreamView,
    get_stage,
    upstream_closure,
)
from pipeline.shard_items import ShardRun, run_items
from pipeline.shard_pool import run_shards
from pipeline.stage_plan import RunSpec, _StagePlan
from pipeline.upstream import (
    GATHERED,
    load_configs,
    load_upstream,
    num_shards_of,
    stage_instance,
    stage_params_hash,
)

__all__ = [
    "RunSpec",
    "ShardReport",
    "run_stage",
    "load_configs",
    "load_upstream",
    "shard_range",
    "gather_stage",
    "GATHERED",
]


@dataclass(frozen=True)
class ShardReport:
    shard: int
    skipped: bool
    path: Path
    manifest: Mapping[str, Any]


def shard_range(n_items: int, shard: int, num_shards: int) -> tuple[int, int]:
    """Contiguous block [start, stop) of the global item list for ``shard`` of ``num_shards``."""
    return (shard * n_items) // num_shards, ((shard + 1) * n_items) // num_shards


def _upstream_ids(upstream: Mapping[str, UpstreamView]) -> list[dict[str, Any]]:
    return [
        {"stage": v.stage, "shard": m["shard"]["index"], "artifact_id": m["artifact_id"]}
        for v in upstream.values()
        for m in v.manifests
    ]


def run_stage(spec: RunSpec, executor: Executor | None = None) -> list[ShardReport]:
    """Runs (or resumes) a stage; returns one report per shard it was asked for."""
    executor = executor or SerialExecutor()
    stage_cls = get_stage(spec.stage)
    stage = stage_instance(stage_cls)
    names = upstream_closure(spec.stage)
    configs = load_configs(spec.sections, names)
    cfg = configs[spec.stage]
    if spec.num_shards is not None:
        if spec.num_shards < 1:
            raise UsageError(f"--num-shards must be at least 1, got {spec.num_shards}")
        if not hasattr(cfg, "num_shards"):
            raise UsageError(f"stage '{spec.stage}' is not sharded; drop --num-shards")
        cfg = type(cfg)(
            **{
                **{f: getattr(cfg, f) for f in cfg.__dataclass_fields__},
                "num_shards": spec.num_shards,
            }
        )
        configs[spec.stage] = cfg
    n_shards = num_shards_of(cfg)
    if spec.shard is not None and not 0 <= spec.shard < n_shards:
        raise UsageError(
            f"shard {spec.shard} is out of range; valid shards for '{spec.stage}': "
            f"0..{n_shards - 1} (num_shards={n_shards})"
        )
    own_hash = stage_params_hash(spec.stage, configs)
    upstream = {
        dep: load_upstream(dep, configs[dep], spec.data_root, stage_params_hash(dep, configs))
        for dep in stage_cls.reads(cfg)
    }
    items = list(stage.plan(cfg, upstream, spec.repo_root))
    stage_root = spec.data_root / spec.stage
    artifacts.clean_stale_temp_dirs(stage_root)
    shards = range(n_shards) if spec.shard is None else [spec.shard]
    up_ids = _upstream_ids(upstream)
    plan = _StagePlan(stage, cfg, configs, own_hash, upstream, up_ids, items, n_shards, spec)
    costs = {
        k: [stage.item_cost(items[i], cfg) for i in range(*shard_range(len(items), k, n_shards))]
        for k in shards
    }
    reports = run_shards(partial(_run_shard, plan), (), costs, executor)
    if spec.shard is None:
        _drop_surplus_shards(stage_root, n_shards)
        gather_stage(spec)
    return reports


def _run_shard(plan: _StagePlan, k: int, executor: Executor) -> ShardReport:
    """One shard, under its inter-process lock (a concurrent run of it waits, then skips)."""
    with shard_lock(plan.spec.data_root, plan.spec.stage, artifacts.shard_dir_name(k)):
        return _run_shard_locked(plan, k, executor)


def _run_shard_locked(plan: _StagePlan, k: int, executor: Executor) -> ShardReport:
    spec, n_shards = plan.spec, plan.n_shards
    stage_root = spec.data_root / spec.stage
    final = stage_root / artifacts.shard_dir_name(k)
    stage_code = type(plan.stage).code_hash(spec.repo_root)
    start, stop = shard_range(len(plan.items), k, n_shards)
    inputs_fp = plan.stage.input_fingerprint(plan.items[start:stop])
    if final.exists() and not spec.force:
        current = _current_manifest(plan, k, final, stage_code, inputs_fp)
        if current is not None:
            return ShardReport(k, True, final, current)
    tmp = artifacts.new_temp_dir(stage_root, final.name)
    t_start = time.time()
    t0 = time.perf_counter()
    try:
        run = run_items(plan, k, (start, stop), tmp, stage_code, executor, t0)
        fields = _manifest_fields(plan, k, (start, stop), stage_code, inputs_fp, run)
        manifest = artifacts.write_manifest(
            tmp,
            **fields,
            timings={
                "started": t_start,
                "wall_s": round(time.perf_counter() - t0, 3),
                "item_s": round(run.item_seconds, 3),  # wall time summed over items
                "stage": dict(run.out.timings),
            },
        )
        artifacts.publish_dir(tmp, final)
    except BaseException as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        if isinstance(exc, DexforgeError | KeyboardInterrupt):
            raise
        if isinstance(exc, ValueError):
            raise InputError(f"{spec.stage} shard {k}: {exc}") from exc
        raise
    info(
        f"{spec.stage} shard {k}/{n_shards}: wrote {final} "
        f"({manifest['counts']}, {manifest['timings']['wall_s']} s)"
    )
    return ShardReport(k, False, final, manifest)


def _current_manifest(
    plan: _StagePlan, k: int, final: Path, stage_code: str, inputs_fp: str
) -> dict[str, Any] | None:
    """The published shard's manifest if it verifies and matches this run (resume), else None."""
    spec, n_shards = plan.spec, plan.n_shards
    try:
        m = artifacts.verify_shard(final)
        if (
            m["params_hash"] == plan.own_hash
            and m.get("code_version", {}).get("stage_code") == stage_code
            and m["upstream"] == plan.up_ids
            and m["shard"] == {"index": k, "count": n_shards}
            and m.get("input_fingerprint", "") == inputs_fp
        ):
            info(f"{spec.stage} shard {k}/{n_shards}: up to date ({final})")
            return m
    except ArtifactError as exc:
        info(f"{spec.stage} shard {k}/{n_shards}: recomputing ({exc})")
    return None


def _manifest_fields(
    plan: _StagePlan,
    k: int,
    item_range: tuple[int, int],
    stage_code: str,
    inputs_fp: str,
    run: ShardRun,
) -> dict[str, Any]:
    """The manifest fields of a computed shard, in their published order (timings excluded)."""
    spec, configs = plan.spec, plan.configs
    return dict(
        stage=spec.stage,
        shard={"index": k, "count": plan.n_shards},
        item_range=list(item_range),
        params_hash=plan.own_hash,
        params={n: config_to_dict(configs[n]) for n in configs},
        code_version={
            **artifacts.code_version([spec.repo_root / "pipeline", spec.repo_root / "stages"]),
            "stage_code": stage_code,
        },
        upstream=plan.up_ids,
        **({"input_fingerprint": inputs_fp} if inputs_fp else {}),
        counts=run.counts,
        rejected_by_reason=run.rejected,
        summary=dict(run.out.summary),
        timing_files=sorted(type(plan.stage).timing_files),
        failures=failure_entries(run.done),
    )


def _drop_surplus_shards(stage_root: Path, n_shards: int) -> None:
    """After a full run with N shards, shard directories >= N are stale: remove them."""
    for p in stage_root.glob("shard-*"):
        try:
            idx = int(p.name.split("-")[1])
        except (IndexError, ValueError):
            continue
        if idx >= n_shards:
            shutil.rmtree(p, ignore_errors=True)
