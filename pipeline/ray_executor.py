"""The Ray executor (``--executor ray``, the ``[ray]`` extra): a stage on a Ray cluster.

Every work item becomes a Ray task asking for the item's resources
(:meth:`~pipeline.registry.Stage.resources`: CPUs, a GPU where a stage declares one); results come
back to this process (the driver) **in item order**, and the driver writes and publishes each
shard exactly as a local run does, so a shard's bytes are the same whatever executor or worker
count made it. Every shard of the stage is open at once (:meth:`RayExecutor.run_shards`): the
cluster schedules the items of all shards together, longest shard first.

Faults: a task whose worker process or node is lost is retried by Ray (:data:`MAX_RETRIES`
times, then the shard fails and publishes nothing); each attempt writes into a private
directory (:class:`~pipeline.shard_items.RetryableItemTask`) so a killed attempt leaves nothing
in the shard. An exception raised by an item is a per-item rejection as locally (never retried).
The driver killed mid-shard leaves only a temporary directory, which the rerun removes before it
resumes (published shards that verify are skipped).

The cluster must see the driver's files at the same paths: the artifact root (``--data``) and the
code (this checkout, put on the workers' ``PYTHONPATH``) on a shared filesystem, and the same
Python environment on every node (docs/cluster.md).
"""

from __future__ import annotations

import os
import socket
import sys
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import FIRST_EXCEPTION, ThreadPoolExecutor, wait
from pathlib import Path
from typing import Any

from pipeline.errors import DexforgeError, UsageError
from pipeline.executors import EXECUTORS, Executor

__all__ = ["RayExecutor", "ClusterError", "MAX_RETRIES", "ADDRESS_ENV", "task_options"]

ADDRESS_ENV = "RAY_ADDRESS"
#: Retries of a task whose worker died (process killed, node lost); exceptions are not retried.
MAX_RETRIES = 3
#: How often a waiting driver thread looks for a cancellation [s].
POLL_S = 0.2
#: Environment variables of the driver the workers get too (the stages package, debug mode).
FORWARDED_PREFIXES = ("DEXFORGE_",)
CODE_ROOT = Path(__file__).resolve().parents[1]


class ClusterError(DexforgeError):
    """The cluster lost an item's worker more often than the retries allow, or went away."""


class _Cancelled(DexforgeError):
    """Another shard of the run failed (or the run was interrupted): this one stops."""


def _import_ray() -> Any:
    try:
        import ray
    except ImportError as exc:
        raise UsageError(
            f"--executor ray needs the ray package ({exc}); install the extra: "
            "pip install -e '.[ray]'"
        ) from None
    return ray


def _call(fn: Callable[[Any], Any], item: Any) -> Any:
    """The body of every task: ``fn(item)`` in a Ray worker."""
    return fn(item)


def task_options(resources: Mapping[str, float] | None) -> dict[str, Any]:
    """Ray task options for one item needing ``resources`` (``CPU``, ``GPU``, custom)."""
    needs = dict(resources or {"CPU": 1.0})
    opts: dict[str, Any] = {
        "num_cpus": float(needs.pop("CPU", 1.0)),
        "num_gpus": float(needs.pop("GPU", 0.0)),
        "max_retries": MAX_RETRIES,
        "retry_exceptions": False,
    }
    if needs:
        opts["resources"] = {k: float(v) for k, v in needs.items()}
    return opts


def _probe(address: str) -> None:
    """A one-line error now, instead of Ray's long wait, when nothing listens at ``address``."""
    if address in ("auto", "local") or address.startswith("ray://"):
        return
    host, sep, port = address.rpartition(":")
    if not sep or not port.isdigit():
        raise UsageError(f"--address '{address}' is not HOST:PORT (e.g. 10.0.0.5:6379) or 'auto'")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=5).close()
    except OSError as exc:
        raise UsageError(
            f"no Ray cluster answers at {address} ({exc}); start one with `ray start --head` "
            "(docs/cluster.md) and pass its address with --address or RAY_ADDRESS"
        ) from None


def _worker_env() -> dict[str, str]:
    """The workers' environment additions: this code on PYTHONPATH, the DEXFORGE_* settings."""
    path = [str(CODE_ROOT), *filter(None, os.environ.get("PYTHONPATH", "").split(os.pathsep))]
    env = {"PYTHONPATH": os.pathsep.join(dict.fromkeys(path))}
    env.update({k: v for k, v in os.environ.items() if k.startswith(FORWARDED_PREFIXES)})
    return env


class _Slots:
    """Counts the tasks in flight across every shard's thread, up to ``limit()`` (re-read at
    most every few seconds: a cluster may grow or shrink during a run)."""

    REFRESH_S = 5.0

    def __init__(self, limit: Callable[[], int]):
        self._limit_fn = limit
        self._limit = limit()
        self._read_at = time.monotonic()
        self._used = 0
        self._cond = threading.Condition()

    def acquire(self, timeout: float) -> bool:
        with self._cond:
            if time.monotonic() - self._read_at > self.REFRESH_S:
                self._limit, self._read_at = self._limit_fn(), time.monotonic()
            if self._used >= self._limit and timeout > 0:
                self._cond.wait(timeout)
            if self._used >= self._limit:
                return False
            self._used += 1
            return True

    def release(self) -> None:
        with self._cond:
            self._used -= 1
            self._cond.notify()


class RayExecutor(Executor):
    """Items as Ray tasks, in item order; every shard of a stage open at once.

    Args:
        workers: the driver keeps at most ``2 * workers`` tasks on the cluster (running or
            queued at a node); None: the cluster's CPUs, re-read during the run.
        address: the cluster's ``HOST:PORT`` (or ``auto``); None: ``$RAY_ADDRESS``.
    """

    fans_out_shards = True

    def __init__(self, workers: int | None, address: str | None):
        address = address or os.environ.get(ADDRESS_ENV, "").strip() or None
        if not address:
            raise UsageError(
                "--executor ray needs a cluster: --address HOST:PORT or RAY_ADDRESS "
                "(start one with `ray start --head`, docs/cluster.md)"
            )
        if workers is not None and workers < 1:
            raise UsageError(f"--workers must be at least 1, got {workers}")
        self._ray = _import_ray()
        _probe(address)
        self.address = address
        self._connect()
        self._fixed = workers
        self._slots = _Slots(self._in_flight_limit)
        self.workers = workers or self._cluster_cpus()
        self._cancel = threading.Event()
        self._driver_lock = threading.Lock()
        self._remote = self._ray.remote(_call)

    def _connect(self) -> None:
        ray = self._ray
        try:
            ray.init(
                address=self.address,
                runtime_env={"env_vars": _worker_env()},
                logging_level="WARNING",
                log_to_driver=True,
            )
        except Exception as exc:  # connection, authentication, version mismatch
            msg = " ".join(str(exc).split())
            raise UsageError(f"cannot join the Ray cluster at {self.address}: {msg}") from None

    def _cluster_cpus(self) -> int:
        return max(1, int(self._ray.cluster_resources().get("CPU", 0)))

    def _in_flight_limit(self) -> int:
        """``2 * workers``; without ``--workers`` the cluster's CPUs now (nodes that join
        during the run get work)."""
        return 2 * (self._fixed or self._cluster_cpus())

    # ---- items -------------------------------------------------------------------------
    def map(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> Iterator[Any]:
        ray = self._ray
        if hasattr(fn, "retryable"):
            fn = fn.retryable()
        opts = task_options(getattr(fn, "resources", None))
        self._check_feasible(opts)
        remote = self._remote.options(**opts)
        fn_ref = ray.put(fn)  # shipped once per shard, not once per item
        pending: dict[Any, int] = {}
        done: dict[int, Any] = {}
        next_submit = next_yield = 0
        try:
            while next_yield < len(items):
                if self._cancel.is_set():
                    raise _Cancelled("cancelled: another shard of this run failed")
                while next_submit < len(items):
                    busy = bool(pending) or next_yield in done
                    if not self._slots.acquire(timeout=0 if busy else POLL_S):
                        break
                    pending[remote.remote(fn_ref, items[next_submit])] = next_submit
                    next_submit += 1
                if next_yield in done:
                    yield done.pop(next_yield)
                    next_yield += 1
                    continue
                if not pending:
                    continue
                ready, _ = ray.wait(list(pending), num_returns=1, timeout=POLL_S)
                for ref in ready:
                    index = pending.pop(ref)
                    self._slots.release()
                    done[index] = self._result(ref, index)
        finally:
            for ref in pending:
                ray.cancel(ref)
                self._slots.release()
        if hasattr(fn, "discard_attempts"):
            fn.discard_attempts()

    def _result(self, ref: Any, index: int) -> Any:
        ray = self._ray
        try:
            return ray.get(ref)
        except ray.exceptions.RayTaskError as exc:  # raised by the item's code: as locally
            cause = getattr(exc, "cause", None)
            if isinstance(cause, BaseException):
                raise cause from None
            raise
        except ray.exceptions.RayError as exc:  # the worker or node died too often
            msg = " ".join(str(exc).split())[:300]
            raise ClusterError(
                f"item {index} of the shard was lost with its worker {MAX_RETRIES + 1} times "
                f"({type(exc).__name__}: {msg}); the shard was not published, a rerun resumes"
            ) from None

    def _check_feasible(self, opts: Mapping[str, Any]) -> None:
        """A one-line error instead of tasks waiting forever for resources no node has."""
        have = self._ray.cluster_resources()
        need = {"CPU": opts["num_cpus"], "GPU": opts["num_gpus"], **opts.get("resources", {})}
        short = {k: v for k, v in need.items() if v > 0 and have.get(k, 0.0) < v}
        if short:
            raise UsageError(
                f"an item needs {short} but the Ray cluster at {self.address} has "
                f"{ {k: have.get(k, 0.0) for k in short} }; add nodes that have them"
            )

    # ---- shards ------------------------------------------------------------------------
    def run_shards(self, run_one: Callable[[int], Any], order: Sequence[int]) -> dict[int, Any]:
        """Every shard side by side in driver threads (started in ``order``), their items on
        the cluster; the first failure cancels the others (their partial work discarded)."""
        self._cancel.clear()
        threads = max(1, min(len(order), max(4, self.workers)))
        results: dict[int, Any] = {}
        with ThreadPoolExecutor(threads, thread_name_prefix="dexforge-shard") as pool:
            futures = {pool.submit(run_one, k): k for k in order}
            try:
                finished, _ = wait(futures, return_when=FIRST_EXCEPTION)
                failed = [f for f in finished if f.exception() is not None]
                if failed:
                    self._cancel.set()
                    for f in futures:
                        f.cancel()
                    wait(futures)  # the others stop within POLL_S, their partial work removed
                    raise failed[0].exception()
            except KeyboardInterrupt:
                self._cancel.set()
                for f in futures:
                    f.cancel()
                raise
            for f, k in futures.items():
                results[k] = f.result()
        return results

    def driver_section(self) -> threading.Lock:
        return self._driver_lock

    def close(self) -> None:
        if self._ray.is_initialized():
            self._ray.shutdown()
        sys.stderr.flush()


EXECUTORS["ray"] = RayExecutor
