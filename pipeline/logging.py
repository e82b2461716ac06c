"""Observability: JSON-lines events per shard and progress bars on stderr.

Events are one JSON object per line: ``{"t": unix time, "event": "start"|"item"|"rejected"|
"end"|..., ...}``. Progress bars appear only when stderr is a terminal.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

from tqdm import tqdm

__all__ = ["EventLog", "progress", "info"]


class EventLog:
    """Appends JSON events to a file (line-buffered, flushed per event)."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self._fh = open(self.path, "a", buffering=1)

    def emit(self, event: str, **fields: Any) -> None:
        rec = {"t": round(time.time(), 3), "event": event, **fields}
        self._fh.write(json.dumps(rec, sort_keys=True, default=str) + "\n")

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()

    def __enter__(self) -> EventLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def progress(total: int, desc: str) -> tqdm:
    """A progress bar on stderr, silent when stderr is not a terminal."""
    return tqdm(
        total=total,
        desc=desc,
        file=sys.stderr,
        disable=not sys.stderr.isatty(),
        dynamic_ncols=True,
        leave=False,
    )


def info(message: str) -> None:
    """One status line on stderr."""
    print(message, file=sys.stderr, flush=True)
