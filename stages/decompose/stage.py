"""The decompose stage: one work item per object, one directory per object in the shard.

Shard layout::

    objects/<object_id>/{object.xml, visual.obj, hull_*.obj, props.json}
    objects.json            index: object id -> props (hull count, mass, errors, source sha256)

The files hold no wall-clock data (timings go to the events log) and no absolute paths, so
the artifact id is a function of the sources' content, the params and the code. Objects whose
mesh content and shaping params are unchanged are restored from the stage's content cache
instead of being decomposed again. An object that cannot be made (unreadable, empty or
degenerate mesh, implausible size, CoACD failure, failed self-check) is a rejection with a
one-line reason naming it; the other objects are published and the summary lists every
failed one.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import statistics
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from pipeline.registry import ItemContext, ItemResult, ShardContext, ShardOutput, Stage, register
from stages.decompose.config import DecomposeConfig
from stages.decompose.core import decompose_object, source_key
from stages.decompose.mesh import MeshError
from stages.decompose.reader import INDEX_FILE, OBJECTS_DIR
from stages.decompose.sources import ObjectSource, list_sources

__all__ = ["Decompose"]

#: props.json "fidelity" entries the shard summary keeps per object
_FIDELITY_KEYS = ("p95_mm", "max_mm", "within")


@register
class Decompose(Stage):
    name = "decompose"
    summary = "object meshes -> MuJoCo objects: CoACD convex hulls, MJCF, physical properties"
    config = DecomposeConfig
    inputs = ()
    outputs = "objects/<id>/{object.xml,visual.obj,hull_*.obj,props.json}, objects.json"
    uses_cache = True

    def plan(self, cfg: DecomposeConfig, upstream: Mapping, repo_root: Path) -> list[ObjectSource]:
        return list_sources(cfg, repo_root)

    def input_fingerprint(self, items: Sequence[ObjectSource]) -> str:
        # the sources' content: a mesh edited in place makes the shard stale
        h = hashlib.sha256()
        for item in items:
            h.update(f"{item.object_id}\0{item.sha256}\n".encode())
        return h.hexdigest()

    def process(self, item: ObjectSource, ctx: ItemContext) -> ItemResult:
        out = ctx.out_dir / OBJECTS_DIR / item.object_id
        out.mkdir(parents=True)
        t0 = time.perf_counter()
        timings: dict[str, float] = {}
        try:
            key = source_key(item, ctx.cfg)
            cached = ctx.restore(key, out)
            if cached:
                props = json.loads((out / "props.json").read_text())
            else:
                props = decompose_object(item, ctx.cfg, out, timings)
                ctx.remember(key, out)
        except MeshError as exc:
            shutil.rmtree(out, ignore_errors=True)
            error = _one_line(item.object_id, exc)
            return ItemResult(item.object_id, False, exc.reason, {"error": error})
        record = {
            "hulls": props.get("hull_count"),
            "volume_error": props.get("volume_error"),
            "fidelity_p95_mm": props.get("fidelity", {}).get("p95_mm"),
            "cached": cached,
            "decompose_seconds": timings.get("total"),
            "timings": timings,
            "wall_seconds": round(time.perf_counter() - t0, 4),
        }
        return ItemResult(item.object_id, True, None, record, payload=props)

    def write_shard(self, results: Sequence[ItemResult], ctx: ShardContext) -> ShardOutput:
        index = {r.key: r.payload for r in results if r.accepted}
        (ctx.out_dir / INDEX_FILE).write_text(json.dumps(index, indent=2, sort_keys=True))
        failed = {r.key: (r.record or {}).get("error", r.reason) for r in results if not r.accepted}
        summary = {
            "objects": {
                k: {
                    "hulls": p.get("hull_count"),
                    "volume_error": p.get("volume_error"),
                    "mass": p.get("mass"),
                    "fidelity": {k: p.get("fidelity", {}).get(k) for k in _FIDELITY_KEYS},
                }
                for k, p in index.items()
            },
            "failed": failed,
        }
        counts = {"items": len(results), "objects": len(index), "failed": len(failed)}
        return ShardOutput(counts, summary)

    def metrics(self, summaries: Sequence[Mapping[str, Any]]) -> Mapping[str, Any]:
        objs = {k: v for s in summaries for k, v in s.get("objects", {}).items()}
        if not objs:
            return {"objects": 0}
        hulls = [v["hulls"] for v in objs.values()]
        errors = [v["volume_error"] for v in objs.values()]
        fid = [v.get("fidelity") or {} for v in objs.values()]
        p95 = [f["p95_mm"] for f in fid if f.get("p95_mm") is not None]
        far = [f["max_mm"] for f in fid if f.get("max_mm") is not None]
        return {
            "objects": len(objs),
            "failed": sum(len(s.get("failed", {})) for s in summaries),
            "hulls_mean": round(statistics.fmean(hulls), 2),
            "hulls_max": max(hulls),
            "volume_error_mean": round(statistics.fmean(errors), 4),
            "volume_error_max": round(max(errors), 4),
            **(
                {
                    "fidelity_p95_mm_median": round(statistics.median(p95), 3),
                    "fidelity_p95_mm_max": round(max(p95), 3),
                    "fidelity_max_mm_max": round(max(far), 3),
                    "fidelity_within": sum(bool(f.get("within")) for f in fid),
                }
                if p95
                else {}
            ),
        }


def _one_line(object_id: str, exc: Exception) -> str:
    """'<object id>: <problem>' on one line (the problem names the file)."""
    msg = " ".join(str(exc).split())
    return msg if msg.startswith(f"{object_id}/") else f"{object_id}: {msg}"
