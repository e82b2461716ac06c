"""The held_states stage: per Task-A skill, a library of held states that pass a disturbance test.

Work items are chunks of ``chunk_size`` grasp attempts over (skill, attempt index): skills in
``cfg.skills`` order, attempts in contacts ``config_id`` order (the first ``max_attempts``
grasp-mode configurations of the skill's object). Each attempt closes, squeezes, lifts (and
tilts), holds and runs the disturbance test (:mod:`stages.held_states.simulate`); a state that
passes is stored and re-checked in a freshly built model with a jittered push (the re-check is
recorded, not used to filter). Shard layout::

    held_states/<skill>.npz     states of the shard (stages.held.states)
    attempts.parquet            one row per attempt: skill, config_id, outcome, test results
    mcap/<skill>_<config>.mcap  the disturbance tests of the shard's first ``mcap_samples``
                                stored states, replayed exactly (stages.held.recording)
"""

from __future__ import annotations

import dataclasses
from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import mujoco
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from pipeline.errors import InputError
from pipeline.registry import (
    ItemContext,
    ItemResult,
    ShardContext,
    ShardOutput,
    Stage,
    item_rng,
    register,
)
from stages.contacts.reader import GRASP_MODES
from stages.decompose.reader import object_dirs
from stages.held.disturbance import DIRECTION_NAMES
from stages.held.fingers import object_pose
from stages.held.recording import MCAP_DIR, EpisodeRecorder
from stages.held.scene import fresh_scene, scene_parts, scene_tools
from stages.held.skills import get_skill
from stages.held.states import (
    HeldStateLibrary,
    capture_state,
    library_from_states,
    restore_state,
    save_library,
)
from stages.held_states.config import HeldStatesConfig
from stages.held_states.library import (
    LIBRARY_DIR,
    read_grasp_configs,
)
from stages.held_states.seed_grasps import seed_configs
from stages.held_states.simulate import disturbance_test, execute_grasp

__all__ = [
    "ATTEMPTS_FILE",
    "DIRECTION_NAMES",
    "HeldItem",
    "HeldStates",
    "HeldStatesInputError",
    "plan_items",
    "run_attempts",
    "seed_configs",
]

ATTEMPTS_FILE = "attempts.parquet"


class HeldStatesInputError(InputError):
    """The upstream artifacts cannot serve the configured skills."""


class HeldItem(NamedTuple):
    """A chunk of grasp attempts of one skill.

    Attributes:
        skill: Task-A skill name.
        object_id: object held.
        object_xml: its object.xml.
        scene_cfg: the contacts stage's scene config (rebuilds its scene).
        first_attempt: skill-local index of the first attempt.
        global_base: global attempt index of the first attempt (seeds).
        config_id: grasp configuration ids.  # (n,)
        hand_q: grasp actions.  # (n, n_action)
        object_pose: object start poses.  # (n, 7)
        free: fingers each grasp does not place, closed onto the object by
            ``phases.wrap_free_fingers`` (contacts grasps); None: the grasps are used as
            they are (IK seeds).  # (n, F)
        source: where the grasps come from: ``contacts:<mode>`` (config_id: the contacts
            row) or ``ik_seed`` (config_id: the seed's index).
    """

    skill: str
    object_id: str
    object_xml: str
    scene_cfg: Any
    first_attempt: int
    global_base: int
    config_id: np.ndarray
    hand_q: np.ndarray
    object_pose: np.ndarray
    free: np.ndarray | None = None
    source: str = ""


def plan_items(
    cfg: HeldStatesConfig,
    objects: Mapping[str, Path],
    grasps: Mapping,
    scene_cfg,
    wrap: bool = False,
    seeded: Mapping | None = None,
) -> list[HeldItem]:
    """The global work items (skills in config order, attempts in config_id order).

    Args:
        cfg: the held_states config.
        objects: object id -> decompose object directory.
        grasps: object id -> :class:`GraspConfigs`.
        scene_cfg: the contacts stage's scene config.
        wrap: give the items the grasps' free fingers (``~in_contact``) to wrap (contacts
            grasps).
        seeded: object id -> IK seed grasps of the skills in ``cfg.seed_skills``, which take
            these (unwrapped) instead of ``grasps``; None: every skill takes ``grasps``.
    """
    items, base = [], 0
    for name in cfg.skills:
        skill = get_skill(name, cfg.objects.get(name))
        if skill.object_id not in objects:
            raise HeldStatesInputError(
                f"skill {name} holds object {skill.object_id!r}, which the decompose artifact "
                f"lacks; decomposed objects: {sorted(objects)}"
            )
        seed = seeded is not None and name in cfg.seed_skills
        configs = (seeded if seed else grasps).get(skill.object_id)
        source = "ik_seed" if seed or not wrap else f"contacts:{cfg.contacts_mode}"
        if configs is None or len(configs.config_id) == 0:
            raise HeldStatesInputError(
                f"the contacts artifact has no {cfg.contacts_mode}-mode configuration of "
                f"{skill.object_id!r} (skill {name}); objects with some: {sorted(grasps)}"
            )
        n = min(cfg.max_attempts, len(configs.config_id))
        xml = str(Path(objects[skill.object_id]) / "object.xml")
        for start in range(0, n, cfg.chunk_size):
            sl = slice(start, min(n, start + cfg.chunk_size))
            items.append(
                HeldItem(
                    name,
                    skill.object_id,
                    xml,
                    scene_cfg,
                    start,
                    base + start,
                    configs.config_id[sl],
                    configs.hand_q[sl],
                    configs.object_pose[sl],
                    ~configs.in_contact[sl] if wrap and not seed else None,
                    source,
                )
            )
        base += n
    return items


def run_attempts(cfg: HeldStatesConfig, item: HeldItem) -> tuple[list[dict], list[dict]]:
    """Run a chunk of attempts.

    Returns:
        (attempt rows, stored-state rows): one row per attempt (outcome and test results) and
        one per stored state (arrays for the library).
    """
    scene, fmap, fingerprint = scene_tools(item.scene_cfg, item.object_xml)
    skill = get_skill(item.skill, cfg.objects.get(item.skill))
    model = scene.model
    phases = cfg.phases
    if skill.squeeze is not None:
        phases = dataclasses.replace(phases, squeeze=skill.squeeze)
    data, scratch = mujoco.MjData(model), mujoco.MjData(model)
    fresh = None
    attempts, stored = [], []
    for k in range(len(item.config_id)):
        row = {
            "skill": item.skill,
            "object_id": item.object_id,
            "config_id": int(item.config_id[k]),
            "grasp_source": item.source,
            "attempt": item.first_attempt + k,
        }
        free = None if item.free is None else item.free[k]
        outcome = execute_grasp(
            scene, data, item.hand_q[k], skill, phases, fmap, item.object_pose[k], free
        )
        row.update(reason=outcome.reason, stored=False, recheck_passed=False)
        row.update(max_translation=float("nan"), max_rotation_deg=float("nan"))
        if outcome.ok:
            state = capture_state(model, data)
            test = disturbance_test(scene, scratch, state, cfg.disturbance)
            row.update(
                max_translation=float(test.translation.max()),
                max_rotation_deg=float(np.rad2deg(test.rotation.max())),
            )
            if not test.passed:
                row["reason"] = f"disturbance_{DIRECTION_NAMES[test.failed_direction]}"
            else:
                if fresh is None:
                    fresh = fresh_scene(item.scene_cfg, item.object_xml)
                    restore_state(fresh.model, mujoco.MjData(fresh.model), state, fingerprint)
                rng = item_rng(cfg.seed, item.global_base + k)
                scale = 1.0 + cfg.disturbance.recheck_jitter * rng.uniform(-1.0, 1.0)
                fresh_data = mujoco.MjData(fresh.model)
                again = disturbance_test(fresh, fresh_data, state, cfg.disturbance, scale)
                row.update(stored=True, recheck_passed=bool(again.passed))
                forces = outcome.forces
                stored.append(
                    {
                        "state": state,
                        "reference": outcome.reference,
                        "finger_q": data.qpos[scene.finger_qpos_adr].copy(),
                        "object_pose": object_pose(scene, data),
                        "in_contact": forces > cfg.phases.contact_force,
                        "finger_force": forces,
                        "translation": test.translation,
                        "rotation": test.rotation,
                        "config_id": int(item.config_id[k]),
                        "fingerprint": fingerprint,
                    }
                )
        attempts.append(row)
    return attempts, stored


@register
class HeldStates(Stage):
    name = "held_states"
    summary = "per Task-A skill: grasp, lift, hold; keep states that pass a disturbance test"
    config = HeldStatesConfig
    inputs = ("decompose", "contacts")
    outputs = "held_states/<skill>.npz (MuJoCo states + references), attempts.parquet"

    def plan(self, cfg: HeldStatesConfig, upstream: Mapping, repo_root: Path) -> list[HeldItem]:
        objects = object_dirs(upstream["decompose"].shard_dirs)
        contacts = upstream["contacts"]
        scene_cfg = contacts.config.scene
        if cfg.grasp_source == "ik_seed":
            grasps = seed_configs(cfg, objects, scene_cfg)
        else:
            modes = tuple(contacts.config.modes)
            if cfg.contacts_mode not in modes:
                raise HeldStatesInputError(
                    f"held_states.contacts_mode={cfg.contacts_mode!r} but the contacts artifact "
                    f"was made with contacts.modes={list(modes)}; add it there or choose one of "
                    f"{[m for m in modes if m in GRASP_MODES]}"
                )
            grasps = read_grasp_configs(contacts.shard_dirs, cfg.contacts_mode)
            seeded = seed_configs(cfg, objects, scene_cfg, only=cfg.seed_skills)
            return plan_items(cfg, objects, grasps, scene_cfg, wrap=True, seeded=seeded)
        return plan_items(cfg, objects, grasps, scene_cfg)

    def process(self, item: HeldItem, ctx: ItemContext) -> ItemResult:
        attempts, stored = run_attempts(ctx.cfg, item)
        reasons = Counter(r["reason"] for r in attempts if not r["stored"])
        key = f"{item.skill}/{item.first_attempt}"
        record = {"attempts": len(attempts), "stored": len(stored), "rejected": dict(reasons)}
        reason = None if stored else "no_state_passed"
        payload = (item.skill, attempts, stored, item.object_xml, item.scene_cfg)
        return ItemResult(key, bool(stored), reason, record, payload=payload)

    def write_shard(self, results: Sequence[ItemResult], ctx: ShardContext) -> ShardOutput:
        by_skill: dict[str, list[dict]] = {}
        rows: list[dict] = []
        for r in results:
            skill, attempts, stored = r.payload[:3]
            by_skill.setdefault(skill, []).extend(stored)
            rows.extend(attempts)
        summary: dict[str, Any] = {"skills": {}}
        parts = {r.payload[0]: scene_parts(r.payload[4], r.payload[3]) for r in results}
        for skill, stored in by_skill.items():
            lib = _library(skill, stored, rows)._replace(parts=parts[skill] if stored else "")
            save_library(ctx.out_dir / LIBRARY_DIR / f"{skill}.npz", lib)
        for skill in by_skill:
            mine = [r for r in rows if r["skill"] == skill]
            summary["skills"][skill] = {
                "grasp_source": mine[0]["grasp_source"] if mine else "",
                "attempts": len(mine),
                "stored": sum(r["stored"] for r in mine),
                "recheck_passed": sum(r["recheck_passed"] for r in mine),
                "rejected": dict(Counter(r["reason"] for r in mine if not r["stored"])),
            }
        pq.write_table(pa.Table.from_pylist(rows), ctx.out_dir / ATTEMPTS_FILE)
        summary["mcap"] = _write_samples(ctx.cfg, [r.payload for r in results], ctx.out_dir)
        counts = {
            "attempts": len(rows),
            "states": sum(len(v) for v in by_skill.values()),
        }
        return ShardOutput(counts, summary)

    def metrics(self, summaries: Sequence[Mapping[str, Any]]) -> Mapping[str, Any]:
        total: dict[str, Counter] = {}
        for s in summaries:
            for skill, v in s.get("skills", {}).items():
                c = total.setdefault(skill, Counter())
                c.update({k: v[k] for k in ("attempts", "stored", "recheck_passed")})
                c.update({f"rejected/{k}": n for k, n in v["rejected"].items()})
        out = {}
        for skill, c in total.items():
            out[skill] = {
                **dict(c),
                "success_rate": round(c["stored"] / max(1, c["attempts"]), 4),
                "recheck_survival": round(c["recheck_passed"] / max(1, c["stored"]), 4),
            }
        return out


def _write_samples(cfg: HeldStatesConfig, payloads, out_dir: Path) -> list[str]:
    """Re-run the disturbance tests of the shard's first ``cfg.mcap_samples`` stored states
    with an MCAP recorder (exact restore: the same test as the stored one)."""
    written: list[str] = []
    for skill, _, stored, object_xml, scene_cfg in payloads:
        for s in stored:
            if len(written) >= cfg.mcap_samples:
                return written
            scene, fmap, _ = scene_tools(scene_cfg, object_xml)
            name = f"{skill}_{s['config_id']:06d}.mcap"
            meta = {
                "stage": "held_states",
                "skill": skill,
                "config_id": str(s["config_id"]),
                "episode": "disturbance test: +x -x +y -y +z -z pushes",
            }
            with EpisodeRecorder(Path(out_dir) / MCAP_DIR / name, scene, fmap, meta) as rec:
                test = disturbance_test(
                    scene, mujoco.MjData(scene.model), s["state"], cfg.disturbance, on_step=rec
                )
                rec.update_metadata({"passed": str(test.passed)})
            if not np.array_equal(test.translation, s["translation"]):
                raise RuntimeError(f"disturbance test of {skill}/{s['config_id']} did not replay")
            written.append(f"{MCAP_DIR}/{name}")
    return written


def _library(skill: str, stored: list[dict], rows: list[dict]) -> HeldStateLibrary:
    object_id = next((r["object_id"] for r in rows if r["skill"] == skill), "")
    return library_from_states(skill, object_id, stored)
