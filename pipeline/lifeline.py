"""Pool workers die with the process that started them.

A worker process of the local pool runs :func:`die_with_parent` as its initializer: a daemon
thread polls the parent's pid and ends the worker as soon as the parent is gone, so a
``kill -9`` of ``python -m pipeline.stage ... --workers N`` leaves no worker (and, once the
workers have exited, no multiprocessing resource tracker, which lives while any of them holds
its pipe).

Why a watchdog thread and not Linux's ``PR_SET_PDEATHSIG``: the parent-death signal fires when
the *thread* that started the worker exits, not the process, and the pool starts workers from
whichever thread submits work; a shard run from a short-lived thread would kill its pool. The
watchdog is portable and thread-agnostic; its one limit is that a worker busy in a C call that
holds the GIL notices its parent's death when that call returns.

A worker also exits without tearing its interpreter down (:func:`_exit_now`, the last exit
handler to run): it has sent every result by then, and the module teardown of torch, scipy and
the rest costs ~1-2.5 s per worker at the end of every stage run, for nothing.
"""

from __future__ import annotations

import atexit
import os
import sys
import threading
import time

__all__ = ["die_with_parent", "POLL_S"]

POLL_S = 0.2


def _watch(parent_pid: int, poll_s: float) -> None:
    while os.getppid() == parent_pid:
        time.sleep(poll_s)
    os._exit(70)  # the parent is gone: nobody will read this worker's results


def _exit_now() -> None:
    """Ends the worker at once (streams flushed) instead of finalizing its interpreter."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    os._exit(0)


def die_with_parent(parent_pid: int, poll_s: float = POLL_S) -> None:
    """Worker initializer: exits this process when ``parent_pid`` is no longer its parent.

    Args:
        parent_pid: the pid of the process that created the pool.
        poll_s: how often the parent is checked [s].
    """
    if os.getppid() != parent_pid:  # the parent died before this worker started
        os._exit(70)
    atexit.register(_exit_now)  # registered first, so it runs after every later exit handler
    threading.Thread(
        target=_watch, args=(parent_pid, poll_s), name="die-with-parent", daemon=True
    ).start()
