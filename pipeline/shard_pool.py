"""Runs whole shards of one stage side by side on an executor's workers.

A stage asked for several shards normally runs them one after another, each shard's items
spread over the workers. When a stage's shards hold fewer items than there are workers (train:
one model per shard), that leaves workers idle; then the runner hands *whole shards* to the
workers instead, longest-expected first, and each worker runs its shard's items serially in
their global order, exactly as ``--workers 1`` does. A shard's bytes therefore never depend on
the worker count or on which shards ran beside it. An executor that fans out shards (Ray:
:attr:`~pipeline.executors.Executor.fans_out_shards`) gets every shard at once instead, longest
first, each one's items as cluster tasks, assembled and published by this process.

Which way is chosen is a pure function of the items' expected costs
(:meth:`~pipeline.registry.Stage.item_cost`) and the worker count, never of timings.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

from pipeline.executors import Executor, SerialExecutor

__all__ = ["lpt_order", "lpt_makespan", "items_makespan", "side_by_side", "run_shards"]


def lpt_order(costs: Mapping[int, float]) -> list[int]:
    """Shard indices longest-expected first (ties: lower index first)."""
    return sorted(costs, key=lambda k: (-costs[k], k))


def lpt_makespan(costs: Sequence[float], workers: int) -> float:
    """Expected wall cost of running ``costs`` (whole jobs) longest-first on ``workers``."""
    loads = [0.0] * max(1, workers)
    for c in sorted(costs, reverse=True):
        i = loads.index(min(loads))
        loads[i] += c
    return max(loads)


def items_makespan(shard_item_costs: Sequence[Sequence[float]], workers: int) -> float:
    """Expected wall cost of running shards one after another, each shard's items spread over
    ``workers`` (a shard takes at least its longest item)."""
    return sum(lpt_makespan(c, workers) for c in shard_item_costs if len(c))


def side_by_side(shard_item_costs: Sequence[Sequence[float]], workers: int) -> bool:
    """Whether whole shards side by side are expected to finish strictly sooner than one
    shard at a time with its items on every worker."""
    if workers < 2 or len(shard_item_costs) < 2:
        return False
    totals = [float(sum(c)) for c in shard_item_costs]
    return lpt_makespan(totals, workers) < items_makespan(shard_item_costs, workers)


class _ShardInWorker:
    """Picklable job: runs one whole shard in a worker process, its items serially."""

    def __init__(self, run_one: Callable[..., Any], args: tuple):
        from pipeline import registry

        self.run_one = run_one
        self.args = args
        self.shared_code = registry._SHARED_CODE  # this process's view of the stages' code

    def __call__(self, k: int) -> Any:
        from pipeline import registry

        # the upstream stages and shared code that version the stage, as the parent sees them,
        # so the worker writes the stage code version (and caches keyed on it) the parent would
        registry.load_stage_package()
        registry.declare_shared_code(*self.shared_code)
        return self.run_one(k, *self.args, SerialExecutor())


def run_shards(
    run_one: Callable[..., Any],
    args: tuple,
    shard_item_costs: Mapping[int, Sequence[float]],
    executor: Executor,
) -> list[Any]:
    """Runs ``run_one(k, *args, executor)`` for every shard ``k`` of ``shard_item_costs`` and
    returns the reports in shard order: whole shards side by side on the executor's workers
    when :func:`side_by_side` says so, else one after another on ``executor``."""
    shards = sorted(shard_item_costs)
    if executor.fans_out_shards:  # a cluster: every shard open at once, items as its work
        order = lpt_order({k: float(sum(shard_item_costs[k])) for k in shards})
        done = executor.run_shards(lambda k: run_one(k, *args, executor), order)
        return [done[k] for k in shards]
    if not side_by_side([shard_item_costs[k] for k in shards], executor.workers):
        return [run_one(k, *args, executor) for k in shards]
    order = lpt_order({k: float(sum(shard_item_costs[k])) for k in shards})
    done = dict(zip(order, executor.map(_ShardInWorker(run_one, args), order), strict=True))
    return [done[k] for k in shards]
