"""Executes one shard's items: the picklable per-item task, their events and rejection counts.

The runner (``pipeline/runner.py``) decides which shards to compute and publishes them; this
module runs one shard's items into its temporary directory and writes the stage's shard files.
"""

from __future__ import annotations

import os
import shutil
import time
import uuid
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pipeline import artifacts
from pipeline.errors import InputError, UsageError
from pipeline.executors import Executor
from pipeline.failures import ItemFailure, error_bucket, run_item
from pipeline.logging import EventLog, progress
from pipeline.registry import (
    ItemContext,
    ItemResult,
    ShardContext,
    get_stage,
    item_seed,
)
from pipeline.stage_plan import _StagePlan
from pipeline.upstream import stage_instance

#: Under a shard's temporary directory: the private directories of item attempts in flight.
ATTEMPTS_DIR = ".attempts"


class ItemTask:
    """Picklable callable run in workers: looks the stage up and processes one item."""

    def __init__(self, stage_name: str, base: Mapping[str, Any]):
        self.stage_name = stage_name
        self.base = dict(base)

    @property
    def resources(self) -> dict[str, float]:
        """What one item needs on a cluster (:meth:`~pipeline.registry.Stage.resources`)."""
        return dict(stage_instance(get_stage(self.stage_name)).resources(self.base["cfg"]))

    def __call__(self, job: tuple[int, Any]) -> tuple[ItemResult, float]:
        return self._run(job, self.base["out_dir"])

    def retryable(self) -> RetryableItemTask:
        """This task for an executor that retries an item whose worker was lost."""
        return RetryableItemTask(self.stage_name, self.base)

    def _run(self, job: tuple[int, Any], out_dir: Path) -> tuple[ItemResult, float]:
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
            out_dir=out_dir,
            upstream=self.base["upstream"],
            cache_dir=self.base["cache_dir"],
            repo_root=self.base["repo_root"],
            stage_code=self.base.get("stage_code", ""),
        )
        t0 = time.perf_counter()
        result = run_item(stage, item, ctx)  # an ordinary exception rejects only this item
        return result, time.perf_counter() - t0


class RetryableItemTask(ItemTask):
    """An item task whose every attempt writes into a private directory under the shard's
    (``.attempts/``), moved into the shard's directory file by file only once the attempt
    finished. An attempt killed with its worker (the cluster then retries the item) leaves only
    its private directory, which :meth:`discard_attempts` removes before the shard is written;
    a kill during the move is repaired by the retry's move (same files, replaced)."""

    def __call__(self, job: tuple[int, Any]) -> tuple[ItemResult, float]:
        final = Path(self.base["out_dir"])
        attempt = final / ATTEMPTS_DIR / f"{job[0]}-{uuid.uuid4().hex[:12]}"
        attempt.mkdir(parents=True)
        out = self._run(job, attempt)
        for src in sorted(attempt.rglob("*")):
            if src.is_file() or src.is_symlink():
                dest = final / src.relative_to(attempt)
                dest.parent.mkdir(parents=True, exist_ok=True)
                os.replace(src, dest)
            elif src.is_dir():
                (final / src.relative_to(attempt)).mkdir(parents=True, exist_ok=True)
        shutil.rmtree(attempt, ignore_errors=True)
        return out

    def discard_attempts(self) -> None:
        """Removes what attempts killed with their workers left (call after every item)."""
        shutil.rmtree(Path(self.base["out_dir"]) / ATTEMPTS_DIR, ignore_errors=True)


def log_item(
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


def check_not_all_failed(name: str, k: int, done: list[tuple[int, ItemResult]]) -> None:
    """A shard whose every item raised is a systematic error: abort, publish nothing."""
    failed = [r for _, r in done if isinstance(r, ItemFailure)]
    if done and len(failed) == len(done):
        raise InputError(
            f"{name} shard {k}: all {len(done)} items failed, nothing published "
            f"(first: {failed[0].reason})"
        )


@dataclass
class ShardRun:
    """What executing one shard's items produced (before its manifest is written)."""

    done: list[tuple[int, ItemResult]]  # every item, in order, failures included
    rejected: dict[str, int]  # rejection counts by reason
    item_seconds: float  # wall time summed over items
    out: Any  # the stage's write_shard result
    counts: dict[str, Any]


def run_items(
    plan: _StagePlan,
    k: int,
    item_range: tuple[int, int],
    tmp: Path,
    stage_code: str,
    executor: Executor,
    t0: float,
) -> ShardRun:
    """Executes the shard's items into ``tmp``, logs their events and writes the shard's files."""
    spec, stage, n_shards = plan.spec, plan.stage, plan.n_shards
    start, stop = item_range
    cache_dir = spec.data_root / ".cache" / spec.stage if stage.uses_cache else None
    task = ItemTask(
        spec.stage,
        {
            "cfg": plan.cfg,
            "out_dir": tmp,
            "upstream": plan.upstream,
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
        jobs = [(i, plan.items[i]) for i in range(start, stop)]
        for (index, _), (result, secs) in zip(jobs, executor.map(task, jobs), strict=True):
            item_seconds += secs
            done.append((index, result))
            if not isinstance(result, ItemFailure):
                results.append(result)
            log_item(events, index, result, secs, rejected)
            bar.update(1)
        bar.close()
        check_not_all_failed(spec.stage, k, done)
        shard_ctx = ShardContext(
            spec.stage, plan.cfg, k, n_shards, (start, stop), tmp, plan.upstream, spec.repo_root
        )
        with executor.driver_section():  # stage code in the driver: one shard at a time
            out = stage.write_shard(results, shard_ctx)
        counts = {**dict(out.counts), "rejected": sum(rejected.values())}
        events.emit(
            "end",
            counts=counts,
            rejected=rejected,
            seconds=round(time.perf_counter() - t0, 3),
        )
    return ShardRun(done, rejected, item_seconds, out, counts)
