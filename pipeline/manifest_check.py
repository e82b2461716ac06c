"""Checks of a manifest's own fields: their schema, and their agreement with the shard's files.

The file table and the artifact id guard the bytes; these checks guard what the manifest says
about them: ``counts['rejected']`` against ``rejected_by_reason``, both against the item and
rejection events of ``events.jsonl``, the item range against the number of item events, and
the stage's final counts against the ``end`` event.
"""

from __future__ import annotations

import json
import re
from collections import Counter
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from pipeline.errors import ArtifactError

__all__ = ["check_schema", "check_against_events"]

_SHA256 = re.compile(r"[0-9a-f]{64}")


def _is_int(x: Any) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def check_schema(path: Path, m: Mapping[str, Any]) -> None:
    """Refuses a manifest whose fields have the wrong shape, naming the field.

    Args:
        path: the manifest file (for the message).
        m: the parsed manifest.
    """

    def bad(field: str, what: str) -> ArtifactError:
        return ArtifactError(f"{path}: manifest field '{field}' {what}")

    if not isinstance(m["stage"], str) or not m["stage"]:
        raise bad("stage", "must be a stage name")
    shard = m["shard"]
    if not (
        isinstance(shard, Mapping) and _is_int(shard.get("index")) and _is_int(shard.get("count"))
    ):
        raise bad("shard", "must be {index: int, count: int}")
    if shard["count"] < 1 or not -1 <= shard["index"] < shard["count"]:
        raise bad(
            "shard", f"has index {shard['index']} outside 0..count-1 (count {shard['count']})"
        )
    if not isinstance(m["params_hash"], str):
        raise bad("params_hash", "must be a string")
    files = m["files"]
    if not isinstance(files, Mapping):
        raise bad("files", "must map paths to {size, sha256}")
    for rel, entry in files.items():
        if not (
            isinstance(entry, Mapping)
            and _is_int(entry.get("size"))
            and entry["size"] >= 0
            and isinstance(entry.get("sha256"), str)
            and _SHA256.fullmatch(entry["sha256"])
        ):
            raise bad(f"files.{rel}", "must be {size: int >= 0, sha256: 64 hex digits}")
    counts = m.get("counts", {})
    if not isinstance(counts, Mapping) or not all(
        isinstance(v, int | float) and not isinstance(v, bool) for v in counts.values()
    ):
        raise bad("counts", "must map names to numbers")
    by_reason = m.get("rejected_by_reason", {})
    if not isinstance(by_reason, Mapping) or not all(
        _is_int(v) and v >= 0 for v in by_reason.values()
    ):
        raise bad("rejected_by_reason", "must map reasons to counts >= 0")
    rng = m.get("item_range")
    if rng is not None and not (
        isinstance(rng, list) and len(rng) == 2 and all(map(_is_int, rng)) and 0 <= rng[0] <= rng[1]
    ):
        raise bad("item_range", "must be [start, stop] with 0 <= start <= stop")
    for u in m.get("upstream", []):
        if not (isinstance(u, Mapping) and {"stage", "shard", "artifact_id"} <= set(u)):
            raise bad("upstream", "entries must be {stage, shard, artifact_id}")
    for name in m.get("timing_files", []):
        if name not in files:
            raise bad("timing_files", f"names '{name}', which the file table does not list")
    if "rejected" in counts and by_reason and counts["rejected"] != sum(by_reason.values()):
        raise bad(
            "counts.rejected",
            f"is {counts['rejected']}, but rejected_by_reason sums to {sum(by_reason.values())}",
        )
    n_errors = sum(v for k, v in by_reason.items() if k.startswith("error: "))
    failures = m.get("failures", [])
    if "failures" in m and len(failures) != n_errors:
        raise bad("failures", f"lists {len(failures)} items, rejected_by_reason {n_errors} errors")


def check_against_events(root: Path, m: Mapping[str, Any], events_name: str) -> None:
    """Checks the manifest's counts against its shard's (already hash-verified) events log.

    Only manifests the runner wrote (with ``item_range``) are checked; a shard without an
    events log (a gathered output) has nothing to compare.
    """
    path = root / events_name
    if events_name not in m["files"] or "item_range" not in m:
        return
    items = 0
    reasons: Counter[str] = Counter()
    end: Mapping[str, Any] | None = None
    for n, line in enumerate(path.read_text().splitlines(), 1):
        try:
            ev = json.loads(line)
        except json.JSONDecodeError:
            raise ArtifactError(f"{path}:{n}: not a JSON event") from None
        kind = ev.get("event")
        if kind == "item":
            items += 1
        elif kind == "rejected":
            reasons[str(ev.get("reason"))] += 1
        elif kind == "end":
            end = ev
    where = root / "manifest.json"
    start, stop = m["item_range"]
    if items + sum(reasons.values()) != stop - start:
        raise ArtifactError(
            f"{where}: item_range {m['item_range']} covers {stop - start} items, "
            f"{path.name} records {items} accepted and {sum(reasons.values())} rejected"
        )
    by_reason = dict(m.get("rejected_by_reason", {}))
    if dict(reasons) != by_reason:
        raise ArtifactError(
            f"{where}: rejected_by_reason {by_reason} differs from the rejections in "
            f"{path.name} {dict(reasons)}"
        )
    if end is not None and "counts" in end and dict(end["counts"]) != dict(m.get("counts", {})):
        raise ArtifactError(
            f"{where}: counts {dict(m.get('counts', {}))} differ from those the run reported "
            f"in {path.name} {dict(end['counts'])}"
        )
