"""Executors: how work items run. One interface, a local process pool by default.

An executor maps a picklable function over picklable items and yields results **in item
order**, whatever order workers finish in, so results never depend on the worker count. A
distributed engine plugs in by implementing :class:`Executor` and registering it under a name
(``--executor NAME``); no stage changes.
"""

from __future__ import annotations

import contextlib
import importlib
import multiprocessing as mp
import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Any

from pipeline.errors import UsageError
from pipeline.lifeline import die_with_parent

__all__ = ["Executor", "SerialExecutor", "LocalExecutor", "make_executor", "EXECUTORS"]


class Executor:
    """Runs ``fn(item)`` for each item and yields the results in item order."""

    workers: int = 1
    #: True when the executor runs every shard of a stage at once (the driver keeps all of
    #: them open and the cluster schedules their items together); then the runner hands it
    #: the shards through :meth:`run_shards` instead of running them one after another.
    fans_out_shards: bool = False

    def map(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> Iterator[Any]:
        raise NotImplementedError

    def run_shards(self, run_one: Callable[[int], Any], order: Sequence[int]) -> dict[int, Any]:
        """Runs ``run_one(k)`` for every shard ``k`` of ``order`` (started in that order) in
        this process, side by side; returns the results by shard. Only when
        :attr:`fans_out_shards`."""
        raise NotImplementedError

    def driver_section(self) -> contextlib.AbstractContextManager[None]:
        """Held around the driver-side stage code of a shard (``write_shard``): an executor
        that runs shards side by side in driver threads makes it exclusive, so stage code in
        the driver never runs concurrently, exactly as with one shard at a time."""
        return contextlib.nullcontext()

    def warm(self, modules: Sequence[str] = ()) -> None:
        """A start-up hint: get the workers going now, each importing ``modules`` (the stage's
        module), while the caller does its own start-up, instead of when the first item
        arrives. Changes no result; a failed import surfaces with the first item that needs
        it. A no-op unless the executor has workers to start."""

    def close(self) -> None:
        """Releases workers."""

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class SerialExecutor(Executor):
    """Runs everything in this process (``--workers 1``); the reference for every other one."""

    def map(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> Iterator[Any]:
        for item in items:
            yield fn(item)


class LocalExecutor(Executor):
    """A pool of worker processes on this machine.

    Workers are started with ``spawn`` (no inherited threads or MuJoCo state) and live for the
    whole invocation, so per-process caches (compiled models) are reused across shards. At most
    ``2 * workers`` items are in flight, which bounds memory for large payloads.
    """

    def __init__(self, workers: int):
        if workers < 1:
            raise UsageError(f"--workers must be at least 1, got {workers}")
        self.workers = workers
        self._pool: ProcessPoolExecutor | None = None
        self._warming: list[Future] = []

    def _ensure_pool(self) -> ProcessPoolExecutor:
        if self._pool is None:
            self._pool = ProcessPoolExecutor(
                max_workers=self.workers,
                mp_context=mp.get_context("spawn"),
                initializer=die_with_parent,  # no orphans after a kill -9 of this process
                initargs=(os.getpid(),),
            )
        return self._pool

    def warm(self, modules: Sequence[str] = ()) -> None:
        pool = self._ensure_pool()
        # one task per worker: the pool spawns a process per submit while none is idle, so
        # every worker starts (and imports) now, side by side with the caller's own imports
        self._warming = [pool.submit(_import_modules, tuple(modules)) for _ in range(self.workers)]

    def map(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> Iterator[Any]:
        pool = self._ensure_pool()
        pending: dict[int, Future] = {}
        done: dict[int, Any] = {}
        next_submit = 0
        next_yield = 0
        limit = 2 * self.workers
        try:
            while next_yield < len(items):
                while next_submit < len(items) and len(pending) < limit:
                    pending[next_submit] = pool.submit(fn, items[next_submit])
                    next_submit += 1
                if next_yield in done:
                    yield done.pop(next_yield)
                    next_yield += 1
                    continue
                finished, _ = wait(list(pending.values()), return_when=FIRST_COMPLETED)
                for idx in [i for i, f in pending.items() if f in finished]:
                    done[idx] = pending.pop(idx).result()  # re-raises a worker's exception
        finally:
            for fut in pending.values():
                fut.cancel()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
        self._warming = []


def _import_modules(modules: tuple[str, ...]) -> None:
    """A warm-up task (:meth:`LocalExecutor.warm`): imports ``modules`` in the worker; an
    import error is left to the first real item, which reports it with its context."""
    for name in modules:
        try:
            importlib.import_module(name)
        except Exception:  # noqa: BLE001 - the item that needs the module reports it
            return


def _local(workers: int | None, address: str | None) -> Executor:
    if address:
        raise UsageError("--address is for --executor ray; drop it or add --executor ray")
    workers = (os.cpu_count() or 1) if workers is None else workers
    return SerialExecutor() if workers == 1 else LocalExecutor(workers)


#: name -> factory(workers or None (the default: every core / every CPU of the cluster),
#: cluster address or None). ``ray`` is added by :mod:`pipeline.ray_executor` when imported
#: (the CLI does; ray itself is imported only when a Ray executor is made).
EXECUTORS: dict[str, Callable[[int | None, str | None], Executor]] = {
    "local": _local,
}


def make_executor(name: str, workers: int | None, address: str | None = None) -> Executor:
    """Builds a registered executor; ``workers=None`` means one per CPU core (of the cluster,
    for ``ray``); ``address`` is a cluster's (``ray``: ``HOST:PORT``, else ``RAY_ADDRESS``)."""
    if name not in EXECUTORS:
        raise UsageError(f"unknown executor '{name}'; valid executors: {', '.join(EXECUTORS)}")
    if workers is not None and workers < 1:
        raise UsageError(f"--workers must be at least 1, got {workers}")
    return EXECUTORS[name](workers, address)
