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
from pipeline.failures import ItemFailure, error_bucket, failure_entries, run_item
from pipeline.gather import gather_stage
from pipeline.locks import shard_lock
from pipeline.logging import EventLog, info, progress
from pipeline.registry import (
    ItemContext,
    ItemResult,
    ShardContext,
    Stage,
    UpstreamView,
    get_stage,
    item_seed,
    upstream_closure,
)
from pipeline.shard_pool import run_shards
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
class RunSpec:
    """One invocation of a stage.

    Attributes:
        stage: registered stage name.
        sections: raw params per section (profile and overrides applied).
        data_root: where ``<stage>/`` artifacts live.
        repo_root: the project root (assets, code).
        shard: run only this shard (None: all).
        num_shards: override of the stage's ``num_shards`` param.
        force: recompute shards whose manifest verifies.
        metrics_dir: where ``<stage>.json`` metrics go after a full run (None: not written).
    """

    stage: str
    sections: Mapping[str, Mapping[str, Any]]
    data_root: Path
    repo_root: Path
    shard: int | None = None
    num_shards: int | None = None
    force: bool = False
    metrics_dir: Path | None = None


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


class _ItemTask:
    """Picklable callable run in workers: looks the stage up and processes one item."""

    def __init__(self, stage_name: str, base: Mapping[str, Any]):
        self.stage_name = stage_name
        self.base = dict(base)

    def __call__(self, job: tuple[int, Any]) -> tuple[ItemResult, float]:
        from pipeline.registry import load_stage_package

        index, item = job
        try:
            stage_cls = get_stage(self.stage_name)
        except UsageError:
            load_stage_package()
            stage_cls = get_stage(self.stage_name)
        stage = stage_instance(stage_cls)
        cfg = self.base["cfg"]
        ctx = ItemContext(
            stage=self.stage_name,
            cfg=cfg,
            index=index,
            seed=item_seed(getattr(cfg, "seed", 0), index),
            out_dir=self.base["out_dir"],
            upstream=self.base["upstream"],
            cache_dir=self.base["cache_dir"],
            repo_root=self.base["repo_root"],
            stage_code=self.base.get("stage_code", ""),
        )
        t0 = time.perf_counter()
        result = run_item(stage, item, ctx)  # an ordinary exception rejects only this item
        return result, time.perf_counter() - t0


@dataclass(frozen=True)
class _StagePlan:
    """What every shard of one invocation shares (picklable: whole shards may run in workers).

    Attributes:
        stage, cfg: the stage instance and its validated config.
        configs: the validated configs of the stage and its upstream closure.
        own_hash: the stage's params hash.
        upstream: verified views of the input stages' artifacts; up_ids: their artifact ids.
        items: the global, ordered work items; n_shards: how many shards they are cut into.
        spec: the invocation.
    """

    stage: Stage
    cfg: Any
    configs: Mapping[str, Any]
    own_hash: str
    upstream: Mapping[str, UpstreamView]
    up_ids: list[dict[str, Any]]
    items: list[Any]
    n_shards: int
    spec: RunSpec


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
        for dep in stage_cls.inputs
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


def _log_item(
    events: EventLog,
    index: int,
    result: ItemResult,
    secs: float,
    rejected: dict[str, int],
) -> None:
    """Emits one item's event and counts its rejection (a failure under ``error: <type>``)."""
    if result.accepted:
        events.emit(
            "item", index=index, key=result.key, seconds=round(secs, 4), **dict(result.record or {})
        )
        return
    if isinstance(result, ItemFailure):
        reason = error_bucket(result)
        fields = {"detail": result.reason, **dict(result.record or {})}
    else:
        reason = result.reason or "unspecified"
        fields = dict(result.record or {})
    rejected[reason] = rejected.get(reason, 0) + 1
    events.emit(
        "rejected",
        index=index,
        key=result.key,
        seconds=round(secs, 4),
        **{**fields, "reason": reason},
    )


def _check_not_all_failed(name: str, k: int, done: list[tuple[int, ItemResult]]) -> None:
    """A shard whose every item raised is a systematic error: abort, publish nothing."""
    failed = [r for _, r in done if isinstance(r, ItemFailure)]
    if done and len(failed) == len(done):
        raise InputError(
            f"{name} shard {k}: all {len(done)} items failed, nothing published "
            f"(first: {failed[0].reason})"
        )


def _run_shard_locked(plan: _StagePlan, k: int, executor: Executor) -> ShardReport:
    stage, cfg, configs, spec = plan.stage, plan.cfg, plan.configs, plan.spec
    own_hash, upstream, up_ids, items = plan.own_hash, plan.upstream, plan.up_ids, plan.items
    n_shards = plan.n_shards
    stage_root = spec.data_root / spec.stage
    final = stage_root / artifacts.shard_dir_name(k)
    stage_code = artifacts.source_hash(type(stage).code_dirs(spec.repo_root))
    start, stop = shard_range(len(items), k, n_shards)
    inputs_fp = stage.input_fingerprint(items[start:stop])
    if final.exists() and not spec.force:
        try:
            m = artifacts.verify_shard(final)
            if (
                m["params_hash"] == own_hash
                and m.get("code_version", {}).get("stage_code") == stage_code
                and m["upstream"] == up_ids
                and m["shard"] == {"index": k, "count": n_shards}
                and m.get("input_fingerprint", "") == inputs_fp
            ):
                info(f"{spec.stage} shard {k}/{n_shards}: up to date ({final})")
                return ShardReport(k, True, final, m)
        except ArtifactError as exc:
            info(f"{spec.stage} shard {k}/{n_shards}: recomputing ({exc})")
    tmp = artifacts.new_temp_dir(stage_root, final.name)
    t_start = time.time()
    t0 = time.perf_counter()
    try:
        cache_dir = spec.data_root / ".cache" / spec.stage if stage.uses_cache else None
        task = _ItemTask(
            spec.stage,
            {
                "cfg": cfg,
                "out_dir": tmp,
                "upstream": upstream,
                "cache_dir": cache_dir,
                "repo_root": spec.repo_root,
                "stage_code": stage_code,
            },
        )
        results: list[ItemResult] = []
        done: list[tuple[int, ItemResult]] = []
        rejected: dict[str, int] = {}
        item_seconds = 0.0
        with EventLog(tmp / artifacts.EVENTS) as events:
            events.emit(
                "start",
                stage=spec.stage,
                shard=k,
                num_shards=n_shards,
                items=stop - start,
                first_item=start,
                workers=executor.workers,
            )
            bar = progress(stop - start, f"{spec.stage} {k}/{n_shards}")
            jobs = [(i, items[i]) for i in range(start, stop)]
            for (index, _), (result, secs) in zip(jobs, executor.map(task, jobs), strict=True):
                item_seconds += secs
                done.append((index, result))
                if not isinstance(result, ItemFailure):
                    results.append(result)
                _log_item(events, index, result, secs, rejected)
                bar.update(1)
            bar.close()
            _check_not_all_failed(spec.stage, k, done)
            shard_ctx = ShardContext(
                spec.stage, cfg, k, n_shards, (start, stop), tmp, upstream, spec.repo_root
            )
            out = stage.write_shard(results, shard_ctx)
            counts = {**dict(out.counts), "rejected": sum(rejected.values())}
            events.emit(
                "end",
                counts=counts,
                rejected=rejected,
                seconds=round(time.perf_counter() - t0, 3),
            )
        manifest = artifacts.write_manifest(
            tmp,
            stage=spec.stage,
            shard={"index": k, "count": n_shards},
            item_range=[start, stop],
            params_hash=own_hash,
            params={n: config_to_dict(configs[n]) for n in configs},
            code_version={
                **artifacts.code_version([spec.repo_root / "pipeline", spec.repo_root / "stages"]),
                "stage_code": stage_code,
            },
            upstream=up_ids,
            **({"input_fingerprint": inputs_fp} if inputs_fp else {}),
            counts=counts,
            rejected_by_reason=rejected,
            summary=dict(out.summary),
            timing_files=sorted(type(stage).timing_files),
            failures=failure_entries(done),
            timings={
                "started": t_start,
                "wall_s": round(time.perf_counter() - t0, 3),
                "item_s": round(item_seconds, 3),  # wall time summed over items
                "stage": dict(out.timings),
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


def _drop_surplus_shards(stage_root: Path, n_shards: int) -> None:
    """After a full run with N shards, shard directories >= N are stale: remove them."""
    for p in stage_root.glob("shard-*"):
        try:
            idx = int(p.name.split("-")[1])
        except (IndexError, ValueError):
            continue
        if idx >= n_shards:
            shutil.rmtree(p, ignore_errors=True)
