"""Per-item failures: an exception raised while processing one item rejects that item.

The rule (every stage): when ``Stage.process`` raises an ordinary :class:`Exception` for one
item (a :class:`~pipeline.errors.DexforgeError`, a ``ValueError``, a MuJoCo error, a bug), the
item becomes a rejection counted under ``error: <ExceptionType>`` in the manifest's
``rejected_by_reason``; the one-line reason (item key and error) goes to the manifest's
``failures`` list and to ``events.jsonl`` together with the item's traceback. The shard is
published with the items that succeeded, and the CLI ends with a summary naming every failed
item (exit code 0, or 1 with ``--strict``). What still aborts the run: ``UsageError`` (a bad
command line or parameters, the same for every item), ``MemoryError``, ``KeyboardInterrupt``,
``SystemExit``, a worker that dies, and a shard whose *every* item failed (a systematic error:
nothing is published and the previous output is kept).
"""

from __future__ import annotations

import os
import sys
import traceback
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from pipeline.errors import UsageError
from pipeline.registry import ItemContext, ItemResult, Stage

__all__ = [
    "DEBUG_ENV",
    "ItemFailure",
    "debug_enabled",
    "error_bucket",
    "run_item",
    "failure_lines",
]

DEBUG_ENV = "DEXFORGE_DEBUG"


def debug_enabled() -> bool:
    """True when full tracebacks are wanted (``--traceback`` or ``DEXFORGE_DEBUG=1``)."""
    return os.environ.get(DEBUG_ENV, "").strip().lower() not in ("", "0", "false", "no")


class ItemFailure(ItemResult):
    """A rejection made by the runner because ``process`` raised; ``record`` holds
    ``error`` (the exception type) and ``traceback`` (for ``events.jsonl`` only)."""

    __slots__ = ()


def error_bucket(failure: ItemResult) -> str:
    """The ``rejected_by_reason`` key of a failure: stable across runs (the type, no text)."""
    return f"error: {(failure.record or {}).get('error', 'Exception')}"


def _one_line(text: str, limit: int = 300) -> str:
    line = " ".join(str(text).split())
    return line if len(line) <= limit else line[: limit - 3] + "..."


def run_item(stage: Stage, item: Any, ctx: ItemContext) -> ItemResult:
    """``stage.process(item, ctx)``, with an ordinary exception turned into an ItemFailure."""
    try:
        return stage.process(item, ctx)
    except (UsageError, MemoryError):
        raise
    except Exception as exc:
        key = stage.item_key(item, ctx.index)
        name = type(exc).__name__
        reason = _one_line(f"{key}: {name}: {exc}")
        tb = traceback.format_exc()
        if debug_enabled():
            print(f"{ctx.stage} item {key} failed:\n{tb}", file=sys.stderr, flush=True)
        return ItemFailure(key, False, reason, {"error": name, "traceback": tb})


def failure_lines(stage: str, manifests: Iterable[Mapping[str, Any]]) -> list[str]:
    """The end-of-run summary naming every failed item of the given shard manifests."""
    rows: list[tuple[int, Mapping[str, Any]]] = [
        (m["shard"]["index"], f) for m in manifests for f in m.get("failures", [])
    ]
    if not rows:
        return []
    lines = [
        f"{stage}: {len(rows)} item(s) failed and were rejected; the rest was published "
        f"(tracebacks in the shards' events.jsonl; --strict makes this exit 1):"
    ]
    lines += [f"  shard {k} item {f['index']}: {f['reason']}" for k, f in rows]
    return lines


def failure_entries(results: Sequence[tuple[int, ItemResult]]) -> list[dict[str, Any]]:
    """Manifest ``failures`` entries (index, key, one-line reason) of the failed items."""
    return [
        {"index": i, "key": r.key, "reason": r.reason}
        for i, r in results
        if isinstance(r, ItemFailure)
    ]
