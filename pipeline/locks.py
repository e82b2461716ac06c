"""Inter-process locks: one per shard, held while a process checks, computes and publishes it.

Two processes asked for the same shard (two terminals, a DVC matrix entry run twice) would
otherwise both rename the published directory aside and one would fail. With the lock the
second one waits, then finds the shard up to date (or, with ``--force``, republishes it
cleanly). Locks are ``fcntl.flock`` locks on files under ``<data>/.locks/<stage>/``, outside the
stage's artifact directory so they never enter its outputs; the kernel releases them when the
holder exits, even by ``kill -9``, so a lock file left behind never blocks anyone.
"""

from __future__ import annotations

import fcntl
import os
from collections.abc import Iterator
from contextlib import AbstractContextManager, contextmanager
from pathlib import Path

from pipeline.logging import info

__all__ = ["LOCKS_DIR", "exclusive_lock", "shard_lock"]

LOCKS_DIR = ".locks"


@contextmanager
def exclusive_lock(path: Path, what: str) -> Iterator[None]:
    """Holds an exclusive lock on ``path`` (created), waiting for another holder to finish.

    Args:
        path: the lock file.
        what: what it protects, for the line logged while waiting.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            info(f"{what}: another process is working on it; waiting for its lock ({path})")
            fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # closing the descriptor releases the lock


def shard_lock(data_root: Path, stage: str, shard_name: str) -> AbstractContextManager[None]:
    """The lock of one shard (or of ``gathered``) of a stage under ``data_root``."""
    path = Path(data_root) / LOCKS_DIR / stage / f"{shard_name}.lock"
    return exclusive_lock(path, f"{stage} {shard_name}")
