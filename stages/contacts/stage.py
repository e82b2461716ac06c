"""The contacts stage: IK contact configurations (push, grasp and hold modes) as sharded Parquet.

Work items are chunks of ``chunk_size`` samples over (object, mode, sample index) in a fixed
global order: objects sorted by id, then ``cfg.modes`` in order, then sample index; the modes of
:data:`~stages.contacts.config.LATE_MODES` (hold) follow every object's other modes, again per
object, so that enabling them leaves every other row (its config_id, its draws) unchanged.
Shard files: ``contacts.parquet`` + ``meta.json`` (:mod:`stages.contacts.table`); the manifest
summary holds accepted / rejected-by-reason counts per object and mode.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.config import config_to_dict
from pipeline.registry import ItemContext, ItemResult, ShardContext, ShardOutput, Stage, register
from stages.contacts.chunk import WorkItem, run_chunk
from stages.contacts.config import GRASP_MODES, LATE_MODES, ContactsConfig
from stages.contacts.table import write_contacts
from stages.decompose.reader import INDEX_FILE, object_dirs
from stages.sim.hand_spec import load_hand_spec

__all__ = ["Contacts", "ContactsInputError", "plan_items"]


class ContactsInputError(ValueError):
    """The decompose artifact the contacts stage reads is missing or incomplete."""


def plan_items(cfg: ContactsConfig, objects: Mapping[str, Path]) -> list[WorkItem]:
    """Global work items: per object (sorted), per mode, chunks of samples; the late modes'
    after all of the others (see the module docstring)."""
    xmls = {}
    for object_id in sorted(objects):
        xml = Path(objects[object_id]) / "object.xml"
        if not xml.is_file():
            raise ContactsInputError(
                f"decompose artifact lacks {str(xml)!r} for object {object_id!r}; rerun decompose"
            )
        xmls[object_id] = str(xml)
    early = [m for m in cfg.modes if m not in LATE_MODES]
    late = [m for m in cfg.modes if m in LATE_MODES]
    items, base = [], 0
    for modes in (early, late):
        for object_id, xml in xmls.items():
            for mode in modes:
                n = cfg.samples(mode)
                for start in range(0, n, cfg.chunk_size):
                    stop = min(n, start + cfg.chunk_size)
                    items.append(WorkItem(object_id, xml, mode, start, stop, base))
                base += n
    return items


@register
class Contacts(Stage):
    name = "contacts"
    summary = "IK contact configurations (push/grasp) on every object, checked in MuJoCo"
    config = ContactsConfig
    inputs = ("decompose",)
    outputs = "contacts.parquet (accepted configurations), meta.json"

    def plan(self, cfg: ContactsConfig, upstream: Mapping, repo_root: Path) -> list[WorkItem]:
        load_hand_spec(cfg.hand)  # a bad hand spec fails here, before any work
        view = upstream.get("decompose")
        if view is None or not view.shard_dirs:
            raise ContactsInputError("contacts needs the decompose artifact; run decompose first")
        for d in view.shard_dirs:
            if not (Path(d) / INDEX_FILE).is_file():
                raise ContactsInputError(f"decompose shard {str(d)!r} has no {INDEX_FILE}")
        objects = object_dirs(view.shard_dirs)
        if not objects:
            raise ContactsInputError("the decompose artifact holds no objects")
        return plan_items(cfg, objects)

    def process(self, item: WorkItem, ctx: ItemContext) -> ItemResult:
        res = run_chunk(ctx.cfg, item)
        accepted = len(res.rows["config_id"])
        record = {
            "object": item.object_id,
            "mode": item.mode,
            "samples": item.stop - item.start,
            "accepted": accepted,
            "force_closure": int((res.rows["closure_quality"] > 0).sum()),
            "rejected": res.rejected,
            "chunk_seconds": round(res.seconds, 4),
        }
        key = f"{item.object_id}/{item.mode}/{item.start}-{item.stop}"
        return ItemResult(key, True, None, record, payload=res.rows)

    def write_shard(self, results: Sequence[ItemResult], ctx: ShardContext) -> ShardOutput:
        cfg: ContactsConfig = ctx.cfg
        spec = load_hand_spec(cfg.hand)
        per: dict[str, dict[str, Any]] = {}
        totals: Counter[str] = Counter()
        cols: dict[str, list] = {}
        for r in results:
            rec = r.record or {}
            entry = per.setdefault(rec["object"], {}).setdefault(
                rec["mode"], {"samples": 0, "accepted": 0, "force_closure": 0, "rejected": {}}
            )
            entry["samples"] += rec["samples"]
            entry["accepted"] += rec["accepted"]
            entry["force_closure"] += rec["force_closure"]
            for reason, n in rec["rejected"].items():
                entry["rejected"][reason] = entry["rejected"].get(reason, 0) + n
                totals[f"rejected_{reason}"] += n
            totals["samples"] += rec["samples"]
            totals["accepted"] += rec["accepted"]
            for k, v in r.payload.items():
                cols.setdefault(k, []).append(v)
        rows = {k: np.concatenate(v) for k, v in cols.items()}
        if not rows:  # an empty shard still gets a valid, empty table
            rows = self._empty(cfg, spec)
        meta = {
            "hand": cfg.hand,
            "n_action": spec.n_action,
            "n_joints": len(spec.finger_joints),
            "action_layout": list(spec.action_layout()),
            "finger_joints": list(spec.finger_joints),
            "fingers": list(spec.finger_names),
            "scene": config_to_dict(cfg.scene),
            "modes": list(cfg.modes),
            "frames": {
                "hand_q": "wrist tx,ty,tz [m] from scene.hand_pos, rx,ry,rz [rad] intrinsic xyz",
                "contact_point_obj": "object body frame [m]",
                "pad_uv": "pad site frame x (to tip), y [m]",
            },
        }
        write_contacts(ctx.out_dir, rows, meta)
        counts = {"items": len(results), **dict(sorted(totals.items()))}
        counts.setdefault("accepted", 0)
        return ShardOutput(counts, {"objects": per})

    @staticmethod
    def _empty(cfg: ContactsConfig, spec) -> dict[str, np.ndarray]:
        n_f, n_j = len(spec.fingers), len(spec.finger_joints)
        return {
            "config_id": np.zeros(0, np.int64),
            "object_id": np.zeros(0, object),
            "mode": np.zeros(0, object),
            "hand_q": np.zeros((0, spec.n_action)),
            "finger_q": np.zeros((0, n_j)),
            "object_pose": np.zeros((0, 7)),
            "in_contact": np.zeros((0, n_f), bool),
            "contact_point_obj": np.zeros((0, n_f, 3)),
            "contact_normal_obj": np.zeros((0, n_f, 3)),
            "surface_distance": np.zeros((0, n_f)),
            "pad_uv": np.zeros((0, n_f, 2)),
            "residual": np.zeros(0),
            "iterations": np.zeros(0, np.int32),
            "max_depth": np.zeros(0),
            "closure_quality": np.zeros(0),
        }

    def metrics(self, summaries: Sequence[Mapping[str, Any]]) -> Mapping[str, Any]:
        samples, accepted = Counter(), Counter()
        mode_samples, mode_accepted = Counter(), Counter()
        grasps: dict[str, Counter] = {m: Counter() for m in GRASP_MODES}
        closed: dict[str, Counter] = {m: Counter() for m in GRASP_MODES}
        reasons: Counter[str] = Counter()
        for s in summaries:
            for obj, modes in s.get("objects", {}).items():
                for mode, e in modes.items():
                    samples[obj] += e["samples"]
                    accepted[obj] += e["accepted"]
                    mode_samples[mode] += e["samples"]
                    mode_accepted[mode] += e["accepted"]
                    reasons.update(e["rejected"])
                    if mode in GRASP_MODES:
                        grasps[mode][obj] += e["accepted"]
                        closed[mode][obj] += e.get("force_closure", 0)
        total, acc = sum(samples.values()), sum(accepted.values())
        out = {
            "samples": total,
            "accepted": acc,
            "acceptance_rate": round(acc / total, 4) if total else 0.0,
            "acceptance_rate_per_mode": {
                m: round(mode_accepted[m] / n, 4) for m, n in mode_samples.items() if n
            },
            "rejected": dict(sorted(reasons.items())),
            "acceptance_rate_per_object": {
                o: round(accepted[o] / samples[o], 4) for o in sorted(samples) if samples[o]
            },
        }
        # fraction of accepted grasps whose contacting pads are in force closure
        for mode in GRASP_MODES:
            if mode in mode_samples:
                out[f"{mode}_force_closure_per_object"] = {
                    o: round(closed[mode][o] / n, 4) for o, n in sorted(grasps[mode].items()) if n
                }
        return out
