"""The held_policy stage: per Task-A skill, held states from rollouts of its frozen base policy.

DexCompose's held-state library holds successful post-task states of the Task-A policy. The
held_states stage makes one from scripted IK seed grasps; the primitives stage trains the
frozen policies on demonstrations built from those, so this second library is a stage of its
own after primitives (no cycle). Work items are chunks of ``chunk_size`` rollouts over
(skill, attempt): skills in ``cfg.skills`` order, then attempt index
(:mod:`stages.held_policy.rollouts`). The shard layout is held_states' (so both libraries are
read alike, :mod:`stages.held_policy.reader`)::

    held_states/<skill>.npz     stored states of the shard (stages.held.states)
    attempts.parquet            one row per rollout: skill, attempt, policy success, steps,
                                outcome, disturbance-test results
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from pipeline.errors import InputError
from pipeline.registry import ItemContext, ItemResult, ShardContext, ShardOutput, Stage, register
from stages.decompose.reader import object_dirs
from stages.held.scene import scene_parts
from stages.held.skills import get_skill
from stages.held.states import library_from_states, save_library
from stages.held_policy.config import HeldPolicyConfig
from stages.held_policy.rollouts import PolicyItem, run_rollouts
from stages.held_states.reader import LIBRARY_DIR, load_held_states
from stages.primitives.reader import object_dir_of, policy_dirs

__all__ = ["ATTEMPTS_FILE", "HeldPolicy", "HeldPolicyInputError", "plan_items"]

ATTEMPTS_FILE = "attempts.parquet"


class HeldPolicyInputError(InputError):
    """The upstream artifacts cannot serve the configured skills."""


def plan_items(cfg: HeldPolicyConfig, upstream: Mapping) -> list[PolicyItem]:
    """The global work items (skills in config order, attempts in index order).

    Raises:
        HeldPolicyInputError: a skill whose object the decompose artifact lacks, or whose
            frozen policy the primitives artifact lacks (one line naming what it has).
    """
    objects = object_dirs(upstream["decompose"].shard_dirs)
    scene_cfg = upstream["contacts"].config.scene
    prim = upstream["primitives"]
    prim_dirs = tuple(str(d) for d in prim.shard_dirs)
    have = policy_dirs(prim.shard_dirs)
    items, base = [], 0
    for name in cfg.skills:
        object_id = get_skill(name).object_id
        object_dir = object_dir_of(name, objects)
        if not object_dir:
            raise HeldPolicyInputError(
                f"skill {name} holds object {object_id!r}, which the decompose artifact lacks; "
                f"decomposed objects: {sorted(objects)}"
            )
        if name not in have:
            raise HeldPolicyInputError(
                f"the primitives artifact has no frozen policy of skill {name} (it has: "
                f"{sorted(have)}); add {name} to primitives.skills or drop it from "
                "held_policy.skills"
            )
        refs = load_held_states(upstream["held_states"].shard_dirs, name).reference
        for start in range(0, cfg.attempts, cfg.chunk_size):
            n = min(cfg.attempts, start + cfg.chunk_size) - start
            items.append(
                PolicyItem(
                    name,
                    object_id,
                    object_dir,
                    scene_cfg,
                    prim.config,
                    prim_dirs,
                    refs,
                    start,
                    n,
                    base + start,
                )
            )
        base += cfg.attempts
    return items


@register
class HeldPolicy(Stage):
    name = "held_policy"
    summary = "per Task-A skill: roll out its frozen policy; keep end states that pass the test"
    config = HeldPolicyConfig
    inputs = ("decompose", "contacts", "held_states", "primitives")
    outputs = "held_states/<skill>.npz (MuJoCo states + references), attempts.parquet"

    def plan(self, cfg: HeldPolicyConfig, upstream: Mapping, repo_root: Path) -> list[PolicyItem]:
        return plan_items(cfg, upstream)

    def item_key(self, item: Any, index: int) -> str:
        return f"{item.skill}/{item.first_attempt}"

    def process(self, item: PolicyItem, ctx: ItemContext) -> ItemResult:
        held_cfg = ctx.upstream["held_states"].config
        rows, stored, cpu = run_rollouts(item, held_cfg, ctx.cfg.seed, ctx.cfg.recheck)
        reasons = Counter(r["reason"] for r in rows if not r["stored"])
        record = {"attempts": len(rows), "stored": len(stored), "rejected": dict(reasons)}
        payload = (item, rows, stored, cpu)
        reason = None if stored else "no_state_passed"
        return ItemResult(self.item_key(item, 0), bool(stored), reason, record, payload=payload)

    def write_shard(self, results: Sequence[ItemResult], ctx: ShardContext) -> ShardOutput:
        by_skill: dict[str, list[dict]] = {}
        items: dict[str, PolicyItem] = {}
        rows: list[dict] = []
        cpu: Counter = Counter()
        for r in results:
            item, attempts, stored, seconds = r.payload
            by_skill.setdefault(item.skill, []).extend(stored)
            items.setdefault(item.skill, item)
            rows.extend(attempts)
            cpu[item.skill] += seconds
        summary: dict[str, Any] = {"skills": {}}
        for skill, stored in by_skill.items():
            item = items[skill]
            parts = scene_parts(item.scene_cfg, str(Path(item.object_dir) / "object.xml"))
            lib = library_from_states(skill, item.object_id, stored, parts if stored else "")
            save_library(ctx.out_dir / LIBRARY_DIR / f"{skill}.npz", lib)
            mine = [r for r in rows if r["skill"] == skill]
            summary["skills"][skill] = {
                "grasp_source": "policy",
                "attempts": len(mine),
                "policy_success": sum(r["policy_success"] for r in mine),
                "stored": sum(r["stored"] for r in mine),
                "recheck_passed": sum(r["recheck_passed"] for r in mine),
                "rejected": dict(Counter(r["reason"] for r in mine if not r["stored"])),
            }
        pq.write_table(pa.Table.from_pylist(rows), ctx.out_dir / ATTEMPTS_FILE)
        counts = {"attempts": len(rows), "states": sum(len(v) for v in by_skill.values())}
        timings = {"cpu_s": {s: round(v, 2) for s, v in cpu.items()}}
        return ShardOutput(counts, summary, timings)

    def metrics(self, summaries: Sequence[Mapping[str, Any]]) -> Mapping[str, Any]:
        total: dict[str, Counter] = {}
        for s in summaries:
            for skill, v in s.get("skills", {}).items():
                c = total.setdefault(skill, Counter())
                c.update({k: v[k] for k in ("attempts", "policy_success", "stored")})
                c.update({"recheck_passed": v["recheck_passed"]})
                c.update({f"rejected/{k}": n for k, n in v["rejected"].items()})
        out = {}
        for skill, c in total.items():
            out[skill] = {
                **dict(c),
                "policy_success_rate": round(c["policy_success"] / max(1, c["attempts"]), 4),
                "success_rate": round(c["stored"] / max(1, c["attempts"]), 4),
            }
        return out

    def timing_metrics(self, timings: Sequence[Mapping[str, Any]]) -> Mapping[str, Any]:
        cpu: Counter = Counter()
        for t in timings:
            cpu.update(t.get("cpu_s", {}))
        return {skill: {"rollout_cpu_s": round(v, 2)} for skill, v in cpu.items()}
