"""The primitives stage: DexCompose's primitive skill library, one work item per skill.

Per skill (:func:`stages.primitives.build.build_skill`; a Task-A expert grasps as the
held_states artifact's held states of the skill do): the scripted expert's standalone
evaluation, DART-noised demonstrations, a flow-matching action-chunk base policy trained on
them by behaviour cloning and frozen, and that policy's standalone evaluation on the same
randomized episodes as the expert. With ``num_shards = len(skills)`` every shard builds one
skill. Shard layout::

    data/chunk-000/file-000.parquet, meta/...   the demonstrations (LeRobot v3.0,
                                                stages.datasets): observation.state,
                                                action (executed), action.expert (label)
    policies/<skill>/config.json, model.pt      the frozen policy (stages.primitives.policy)
    evaluation.parquet                          one row per evaluation episode: skill,
                                                controller (expert | policy, and
                                                expert_locked | policy_locked for the skills
                                                of primitives.lock), episode, locked (the
                                                locked fingers, "" if none), success, steps,
                                                time_to_success, failure_reason, progress
    mcap/<skill>_<controller>_<k>.mcap          sample rollouts (Foxglove)

The demonstrations' episode metadata lists each one's locked fingers (``locked``).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from pipeline.errors import InputError
from pipeline.registry import ItemContext, ItemResult, ShardContext, ShardOutput, Stage, register
from stages.datasets import Feature, write_episodes
from stages.decompose.reader import object_dirs
from stages.held.skills import get_skill
from stages.held_states.reader import load_held_states
from stages.primitives.build import LOCKED, SkillItem, build_skill, object_dir_of
from stages.primitives.config import PrimitivesConfig
from stages.primitives.demos import wilson
from stages.primitives.registry import TASK_A

__all__ = ["EVALUATION_FILE", "Primitives", "PrimitivesInputError", "skill_metrics"]

EVALUATION_FILE = "evaluation.parquet"
CONTROLLERS = ("expert", "policy", "expert" + LOCKED, "policy" + LOCKED)
"""The evaluated controllers; the ``_locked`` ones on locked episodes (``primitives.lock``)."""


class PrimitivesInputError(InputError):
    """The upstream artifacts cannot serve the configured skills."""


def _features(obs_dim: int, action_dim: int) -> dict[str, Feature]:
    return {
        "observation.state": Feature("float32", (obs_dim,)),
        "action": Feature("float32", (action_dim,)),
        "action.expert": Feature("float32", (action_dim,)),
    }


def skill_metrics(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Success rate with its Wilson 95 % interval, mean time to success and failure reasons,
    per skill and controller."""
    out: dict[str, Any] = {}
    for skill in dict.fromkeys(r["skill"] for r in rows):
        for controller in CONTROLLERS:
            mine = [r for r in rows if r["skill"] == skill and r["controller"] == controller]
            if not mine:
                continue
            k = sum(r["success"] for r in mine)
            times = [r["time_to_success"] for r in mine if r["success"]]
            lo, hi = wilson(k, len(mine))
            out.setdefault(skill, {})[controller] = {
                "episodes": len(mine),
                "success_rate": round(k / len(mine), 4),
                "ci95": [round(lo, 4), round(hi, 4)],
                "time_to_success_s": round(float(np.mean(times)), 4) if times else None,
                "failures": dict(Counter(r["failure_reason"] for r in mine if not r["success"])),
            }
    return out


@register
class Primitives(Stage):
    name = "primitives"
    summary = "per skill: scripted expert, DART demonstrations, frozen flow-matching base policy"
    config = PrimitivesConfig
    inputs = ("decompose", "contacts", "held_states")
    outputs = "LeRobot demonstrations, policies/<skill>/, evaluation.parquet, mcap/"

    def resources(self, cfg: PrimitivesConfig) -> Mapping[str, float]:
        """A skill trains on ``threads`` torch threads: as many CPUs on a cluster."""
        return {"CPU": float(cfg.threads)}

    def plan(self, cfg: PrimitivesConfig, upstream: Mapping, repo_root: Path) -> list[SkillItem]:
        objects = object_dirs(upstream["decompose"].shard_dirs)
        scene_cfg = upstream["contacts"].config.scene
        items = []
        for name in cfg.skills:
            d = object_dir_of(name, objects)
            if name in TASK_A and not d:
                raise PrimitivesInputError(
                    f"skill {name} holds object {get_skill(name).object_id!r}, which the "
                    f"decompose artifact lacks; decomposed objects: {sorted(objects)}"
                )
            refs = None
            if name in TASK_A:
                refs = load_held_states(upstream["held_states"].shard_dirs, name).reference
            items.append(SkillItem(name, scene_cfg, d, refs))
        return items

    def process(self, item: SkillItem, ctx: ItemContext) -> ItemResult:
        out = build_skill(ctx.cfg, item, ctx.out_dir)
        rows = [r for r in out["rows"] if r["skill"] == item.skill]
        record = {
            c: sum(r["success"] for r in rows if r["controller"] == c)
            for c in CONTROLLERS
            if any(r["controller"] == c for r in rows)
        }
        return ItemResult(item.skill, True, None, record, payload=out)

    def write_shard(self, results: Sequence[ItemResult], ctx: ShardContext) -> ShardOutput:
        outs = [r.payload for r in results]
        rows = [row for o in outs for row in o["rows"]]
        demos = [(o["skill"], k, e) for o in outs for k, e in enumerate(o["demos"])]
        locks = [lock for o in outs for lock in o["demo_locks"]]
        summary: dict[str, Any] = {"skills": skill_metrics(rows), "mcap": []}
        if demos:
            obs_dim, action_dim = demos[0][2].obs.shape[1], demos[0][2].labels.shape[1]
            frames = {
                "observation.state": np.concatenate([e.obs[:-1] for _, _, e in demos]),
                "action": np.concatenate([e.executed for _, _, e in demos]),
                "action.expert": np.concatenate([e.labels for _, _, e in demos]),
            }
            meta = {
                "skill": [s for s, _, _ in demos],
                "demo": [k for _, k, _ in demos],
                "expert_success": [bool(e.success) for _, _, e in demos],
                "locked": ["" if lock is None else lock.label() for lock in locks],
            }
            write_episodes(
                ctx.out_dir,
                _features(obs_dim, action_dim),
                frames,
                [e.steps for _, _, e in demos],
                meta,
                fps=round(1.0 / outs[0]["dt"]),
                tasks=[get_skill(s).description if s in TASK_A else s for s, _, _ in demos],
                robot_type="dexforge_hand",
                extra_info={"stage": "primitives"},
            )
        pq.write_table(pa.Table.from_pylist(rows), ctx.out_dir / EVALUATION_FILE)
        for o in outs:
            summary["mcap"] += o["mcap"]
            summary["skills"][o["skill"]]["final_loss"] = round(
                float(np.mean(o["losses"][-50:])), 5
            )
        counts = {"skills": len(outs), "demos": len(demos), "evaluation_episodes": len(rows)}
        timings = {o["skill"]: {k: round(v, 2) for k, v in o["cpu_s"].items()} for o in outs}
        return ShardOutput(counts, summary, {"cpu_s": timings})

    def metrics(self, summaries: Sequence[Mapping[str, Any]]) -> Mapping[str, Any]:
        out: dict[str, Any] = {}
        for s in summaries:
            out.update(s.get("skills", {}))
        return out
