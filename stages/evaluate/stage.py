"""The evaluate stage: closed-loop relocation in MuJoCo on objects held out from training.

Work items are rollouts ``(method, friction, yaw bin, episode)`` (:mod:`.tasks`). The task of a
(friction, bin, episode) cell, its object, distance bin and goal, comes from ``(seed, task
index)`` in the ``evaluate.*`` seed streams and is the same for every method, so methods are
compared on identical tasks. The objects are ``train.split``'s ``evaluate.split`` part.

Shard layout::

    metrics.json        aggregated success rates, errors, completion times, re-plan latency,
                        the issue's targets checked on the measured numbers
    table.md            the paper-style success table
    plots/success.csv   method, cell, success_rate (``dvc plots``)
    rollouts.csv        one row per rollout
    mcap/<method>-bin<b>-<j>.mcap   sample rollouts (friction A) for Foxglove
"""

from __future__ import annotations

import dataclasses
import functools
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import torch

from pipeline.registry import (
    ItemContext,
    ItemResult,
    ShardContext,
    ShardOutput,
    Stage,
    register,
)
from stages.datasets import EpisodeDataset
from stages.decompose.reader import object_dirs
from stages.evaluate import methods, policies, tasks
from stages.evaluate.config import EvaluateConfig
from stages.evaluate.diagnose import (
    failure_breakdown,
    failure_mode,
    placement_report,
    rollout_diagnostics,
    rollout_record,
)
from stages.evaluate.open_loop import OpenLoopPlan
from stages.evaluate.report import aggregate, markdown_table, plot_rows, write_csv
from stages.policies import load_model
from stages.relocation import planners
from stages.relocation.contact import ContactConfig, planar_yaw
from stages.relocation.geometry import goal_in_start_frame, goal_offset
from stages.relocation.harness import EvaluationError, Rollout, Simulation, Task
from stages.relocation.pinch import PinchFitter
from stages.relocation.placement import PadProjector
from stages.relocation.scripted import scripted_controller
from stages.sim.mcap.episode import write_episode_mcap
from stages.sim.scene_config import scene_from_config
from stages.sim.surface import object_points
from stages.synthesize.reader import SynthesizeConfig, push_configs
from stages.train.reader import grasp_configs, model_dirs, stream_rng, with_variants

__all__ = ["Evaluate"]


@functools.lru_cache(maxsize=8)
def _models(dirs: tuple[tuple[str, str], ...]) -> dict[str, Any]:
    torch.set_num_threads(1)  # the 10 Hz target is for one core
    return {name: load_model(path) for name, path in dirs}


@functools.lru_cache(maxsize=4)
def _library(synth: tuple[str, ...], heldout: tuple[str, ...]) -> tuple[planners.Library, float]:
    ds = EpisodeDataset([Path(p) for p in synth])
    meta = ds.episodes()
    keep = ~np.isin(meta["object_id"].astype(str), list(heldout))
    lengths = meta["length"].astype(int)
    starts = np.cumsum(lengths) - lengths
    rows = np.concatenate(
        [np.arange(s, s + n) for s, n in zip(starts[keep], lengths[keep], strict=True)]
    )
    names = (
        "observation.object_pose_planar",
        "observation.goal_pose",
        "observation.wrist",
        "observation.finger_joints",
    )
    frames = {k: ds.frames(k)[rows] for k in names}
    force, contact = ds.frames("observation.force")[rows], ds.frames("observation.contact")[rows]
    mean_force = float(force[contact > 0].mean()) if (contact > 0).any() else 0.0
    return planners.library_from_sequences(frames, lengths[keep]), mean_force


@functools.lru_cache(maxsize=8)
def _simulation(contacts_cfg: Any, object_xml: str, friction: float, fps: float, tol: float):
    table = dataclasses.replace(
        contacts_cfg.table, friction=(friction, *contacts_cfg.table.friction[1:])
    )
    scene = scene_from_config(dataclasses.replace(contacts_cfg, table=table), Path(object_xml))
    return Simulation(scene, fps, tol)


@functools.lru_cache(maxsize=8)
def _points(object_xml: str, n_points: int, rest: tuple[float, ...], height: float) -> np.ndarray:
    return object_points(Path(object_xml), n_points, np.asarray(rest), height)


def _observed_cloud(
    object_xml: str, n_points: int, rest: np.ndarray, height: float, cfg: EvaluateConfig, task: int
) -> np.ndarray:
    """Task ``task``'s observed cloud (:func:`~stages.evaluate.methods.observed_cloud`): the
    same for every method of the task, drawn from the ``evaluate.cloud`` stream."""
    visual = Path(object_xml).with_name("visual.obj")
    rng = stream_rng(cfg.seed, "evaluate.cloud", task)
    return methods.observed_cloud(visual, n_points, rest, height, cfg.cloud_noise, rng)


@functools.lru_cache(maxsize=8)
def _projector(sim: Simulation, object_xml: str) -> PadProjector:
    return PadProjector(sim.scene, object_xml)


@functools.lru_cache(maxsize=8)
def _fitter(sim: Simulation, object_xml: str, standoff: float, fingers: int) -> PinchFitter:
    return PinchFitter(_projector(sim, object_xml), fingers=fingers, standoff=standoff)


@functools.lru_cache(maxsize=4)
def _object_configs(contacts_dirs: tuple[Path, ...], object_id: str) -> tuple[ContactConfig, ...]:
    """The object's push-mode configurations (privileged: the scripted controller and the
    oracle placement only)."""
    view = SimpleNamespace(shard_dirs=contacts_dirs)
    every = push_configs({"contacts": view}, SynthesizeConfig(configs_per_object=0))
    return tuple(c for c in every if c.object_id == object_id)


@functools.lru_cache(maxsize=4)
def _object_grasps(contacts_dirs: tuple[Path, ...], object_id: str) -> tuple[ContactConfig, ...]:
    """The object's grasp-mode configurations (privileged: the scripted controller and the
    oracle placement only)."""
    return tuple(c for c in grasp_configs(contacts_dirs) if c.object_id == object_id)


@dataclasses.dataclass(frozen=True)
class _Episode:
    """What one rollout item runs on (the loaded inputs are cached per process)."""

    sim: Simulation
    xml: str  # the object's MJCF
    friction: float  # the table's sliding friction
    fps: float  # control rate [Hz]
    task: Task
    models: dict[str, Any]  # model name -> loaded policy
    library: planners.Library
    mean_force: float  # mean contact force of the training pushes [N]
    points: (
        np.ndarray
    )  # the collision hulls' vertex cloud (refined placement), table frame [m]  # (P, 3)
    cloud: np.ndarray  # the observed cloud (learned placement), table frame [m]  # (P, 3)
    gen: torch.Generator  # the item's sampling generator (placement, then planner)


def _episode(item: tasks.Item, cfg: EvaluateConfig, up: Mapping) -> _Episode:
    """The simulation, task (its goal from the item's seed) and inputs of one rollout item."""
    fric, b, object_id = item.friction, item.bin, item.object_id
    contacts_cfg = up["contacts"].config
    synth_cfg = up["synthesize"].config
    train_cfg = up["train"].config
    xml = str(object_dirs(up["decompose"].shard_dirs)[object_id] / "object.xml")
    seen = float(contacts_cfg.table.friction[0])
    friction = seen if fric == "A" else cfg.friction_unseen
    sim = _simulation(contacts_cfg, xml, friction, synth_cfg.fps, synth_cfg.contact_tolerance)
    dirs = model_dirs(up["train"].shard_dirs)
    models = _models(tuple((k, str(v)) for k, v in sorted(dirs.items())))
    library, mean_force = _library(
        tuple(str(p) for p in up["synthesize"].shard_dirs),
        with_variants(train_cfg.split, up["decompose"].shard_dirs).held_out,
    )
    rest = sim.scene.object_rest_pose
    start = np.array([rest[0], rest[1], float(planar_yaw(rest[3:]))])
    goal = tasks.task_goal(cfg, start, item)
    task = Task(object_id, fric, b, goal, start)
    gen = tasks.task_generator(cfg, item)
    n_points, height = models["contact"].config.n_points, contacts_cfg.table.height
    points = _points(xml, n_points, tuple(rest), height)
    cloud = _observed_cloud(xml, n_points, rest, height, cfg, item.task)
    return _Episode(
        sim, xml, friction, synth_cfg.fps, task, models, library, mean_force, points, cloud, gen
    )


def _placement(
    method: str, ep: _Episode, cfg: EvaluateConfig, up: Mapping
) -> tuple[np.ndarray, Any]:
    """The method's placement (wrist 6 + joints) and, for an expert placement, the scripted
    controller that comes with it (None otherwise)."""
    sim, xml, gen, models = ep.sim, ep.xml, ep.gen, ep.models
    start, goal = ep.task.start, ep.task.goal
    offset = goal_offset(start, goal)[0].astype(np.float32)
    kind = methods.spec(method).placement
    if kind == "expert":
        dirs_c = tuple(up["contacts"].shard_dirs)
        hand, scripted, _ = scripted_controller(
            sim.scene,
            _object_configs(dirs_c, ep.task.object_id),
            _object_grasps(dirs_c, ep.task.object_id),
            start,
            goal,
            ep.fps,
            cfg.replan_every,
        )
        return hand, scripted
    if kind == "learned":
        hand = policies.learned_placement(
            models["contact"], ep.cloud, offset, gen, cfg.contact_temperature
        )
        return hand, None
    search = policies.PlacementSearch(
        cfg.contact_candidates,
        cfg.penetration_limit,
        cfg.approach_travel,
        cfg.penetration_step,
        cfg.rim_clearance,
        _projector(sim, xml) if cfg.project_pads else None,
        _fitter(sim, xml, cfg.pinch_standoff, cfg.pinch_fingers) if cfg.fit_pinch else None,
    )
    return policies.place_hand(models["contact"], sim, ep.points, offset, search, gen), None


def _hand_and_planner(
    method: str, ep: _Episode, cfg: EvaluateConfig, up: Mapping
) -> tuple[np.ndarray, Any]:
    """The method's placement (wrist 6 + joints) and planner for the episode
    (:data:`stages.evaluate.methods.SPECS`)."""
    spec = methods.spec(method)
    hand, scripted = _placement(method, ep, cfg, up)
    if spec.dexmove is None:
        return hand, scripted
    models = {**ep.models, "dexmove": ep.models[spec.dexmove]}
    if spec.tafonet is not None:
        models["tafonet"] = ep.models[spec.tafonet]
        base = "wrist_only" if spec.lock_fingers else "closed_loop"
    else:  # no TaFo-Net: the constant rule (ignored by a policy trained without forces)
        base = "heuristic_force"
    start, goal = ep.task.start, ep.task.goal
    planner = planners.make_planner(
        base,
        models,
        ep.library,
        goal_in_start_frame(start, goal)[0].astype(np.float32),
        hand[6:],
        cfg.heuristic_force or ep.mean_force,
        ep.gen,
        cfg.command_history,
        cfg.temperature,
    )
    if spec.open_loop:
        limit = tasks.task_spec(cfg, start, goal).max_time
        planner = OpenLoopPlan(planner, round(limit * ep.fps), cfg.replan_every)
    if spec.scripted_closure and cfg.close_frames > 0:
        planner = policies.CloseFirst(
            planner,
            ep.sim.scene,
            hand,
            ep.fps,
            cfg.replan_every,
            cfg.close_squeeze,
            cfg.close_frames,
        )
    return hand, planner


@register
class Evaluate(Stage):
    name = "evaluate"
    summary = "closed-loop relocation on held-out objects: DexMove vs baselines and ablations"
    config = EvaluateConfig
    inputs = ("decompose", "contacts", "synthesize", "train")
    outputs = "metrics.json, table.md, plots/success.csv, rollouts.csv, mcap/*.mcap"
    timing_files = ("table.md",)  # its Plan [ms] column is wall clock

    def plan(self, cfg: EvaluateConfig, upstream: Mapping, repo_root: Path) -> list[tasks.Item]:
        train_cfg = upstream["train"].config
        dirs = upstream["decompose"].shard_dirs
        evaluated = tasks.evaluated_objects(cfg, train_cfg.split, dirs, object_dirs(dirs))
        have = model_dirs(upstream["train"].shard_dirs)
        need = [m for m in methods.required_models(cfg.methods) if m not in have]
        if need:
            raise EvaluationError(
                f"the train artifact lacks model(s) {need} for methods {list(cfg.methods)}; "
                f"it holds {sorted(have)} (add them to train.models)"
            )
        if cfg.replan_every > train_cfg.future:
            raise EvaluationError(
                f"evaluate.replan_every={cfg.replan_every} exceeds the action chunk "
                f"train.future={train_cfg.future}"
            )
        return tasks.plan_items(cfg, evaluated)

    def process(self, item: tuple, ctx: ItemContext) -> ItemResult:
        item = tasks.Item(*item)
        method, fric, b, j = item.method, item.friction, item.bin, item.episode
        cfg: EvaluateConfig = ctx.cfg
        ep = _episode(item, cfg, ctx.upstream)
        hand, planner = _hand_and_planner(method, ep, cfg, ctx.upstream)
        placement = placement_report(ep.sim, hand, ep.task.goal)
        spec = tasks.task_spec(cfg, ep.task.start, ep.task.goal)
        result = Rollout(ep.sim, spec).run(ep.task, hand, planner)
        rest_quat = ep.sim.scene.object_rest_pose[3:]
        diag = rollout_diagnostics(result, ep.task, ep.fps, rest_quat)
        record = {
            "method": method,
            "friction": fric,
            "friction_value": ep.friction,
            "bin": b,
            "episode": j,
            "distance_bin": item.distance_bin,
            "goal_distance": round(float(np.hypot(*(ep.task.goal[:2] - ep.task.start[:2]))), 5),
            "time_limit": round(spec.max_time, 4),
            **rollout_record(ep.task, result, placement, diag),
            "failure": failure_mode(result, placement, diag, cfg),
        }
        if method in cfg.mcap_methods and fric == "A" and j < cfg.mcap_per_cell:
            path = ctx.out_dir / "mcap" / f"{method}-bin{b}-{j}.mcap"
            meta = {k: str(v) for k, v in record.items()}
            write_episode_mcap(path, ep.sim.scene, result.frames, ep.fps, meta)
        plan_ms = [round(1000 * t, 3) for t in result.plan_times]  # wall clock: timings only
        return ItemResult(f"{method}/{fric}/{b}/{j}", True, None, {"plan_ms": plan_ms}, record)

    def write_shard(self, results: Sequence[ItemResult], ctx: ShardContext) -> ShardOutput:
        cfg: EvaluateConfig = ctx.cfg
        records = [r.payload for r in results]
        plan_ms = [list((r.record or {}).get("plan_ms", [])) for r in results]
        metrics = aggregate(records, cfg.methods, cfg.yaw_bins, cfg.distance_bins)
        for v in metrics["methods"].values():  # latency: wall clock, not content
            for key in ("plan_ms_mean", "plan_ms_p95"):
                v.pop(key, None)
        metrics["failures"] = failure_breakdown(records)
        metrics["objects"] = sorted({str(r["object_id"]) for r in records})
        metrics["split"] = cfg.split
        out = ctx.out_dir
        (out / "metrics.json").write_text(json.dumps(metrics, indent=2, sort_keys=True))
        timed = [{**r, "plan_ms": p} for r, p in zip(records, plan_ms, strict=True)]
        timed_metrics = aggregate(timed, cfg.methods, cfg.yaw_bins, cfg.distance_bins)
        table = {**metrics, **timed_metrics}  # a timing file
        notes = methods.method_notes(cfg.methods)
        (out / "table.md").write_text(markdown_table(table, cfg.yaw_bins, notes))
        (out / "plots").mkdir(exist_ok=True)
        write_csv(out / "plots" / "success.csv", plot_rows(metrics))
        flat = [{k: v for k, v in r.items() if k not in ("plan_ms", "goal")} for r in records]
        write_csv(out / "rollouts.csv", flat)
        counts = {
            "rollouts": len(records),
            "successes": sum(r["success"] for r in records),
            "mcap": len(list((out / "mcap").glob("*.mcap"))) if (out / "mcap").exists() else 0,
        }
        summary = {
            "records": records,
            "methods": list(cfg.methods),
            "yaw_bins": list(cfg.yaw_bins),
            "distance_bins": list(cfg.distance_bins),
            "split": cfg.split,
        }
        by_method: dict[str, list[float]] = {}
        for r, p in zip(records, plan_ms, strict=True):
            by_method.setdefault(r["method"], []).extend(p)
        return ShardOutput(counts, summary, {"plan_ms": by_method})

    def timing_metrics(self, timings: Sequence[Mapping[str, Any]]) -> Mapping[str, Any]:
        """Re-plan latency per method (p95 [ms]) and its target, from the shards' timings."""
        plan: dict[str, list[float]] = {}
        for t in timings:
            for m, ms in t.get("plan_ms", {}).items():
                plan.setdefault(m, []).extend(ms)
        out: dict[str, Any] = {
            m: {"plan_ms_p95": float(np.percentile(ms, 95)) if ms else None}
            for m, ms in plan.items()
        }
        p95 = out.get("closed_loop", {}).get("plan_ms_p95")
        if p95 is not None:
            out["targets"] = {"replan_10hz_one_core": p95 < 100.0}
        return out

    def metrics(self, summaries: Sequence[Mapping[str, Any]]) -> Mapping[str, Any]:
        records = [r for s in summaries for r in s.get("records", [])]
        if not summaries or not records:
            return {}
        first = summaries[0]
        metrics = aggregate(
            records, first["methods"], first["yaw_bins"], first.get("distance_bins", ())
        )
        keys = (
            "success_rate",
            "success_ci95",
            "success_rate_A",
            "success_rate_B",
            "completion_time_s",
        )
        out: dict[str, Any] = {m: {k: v[k] for k in keys} for m, v in metrics["methods"].items()}
        out["targets"] = metrics["targets"]
        for m, v in metrics["methods"].items():
            out[m]["objects"] = {o: c["success_rate"] for o, c in v["objects"].items()}
            out[m]["completion_time_by_distance_s"] = {
                d: c["completion_time_s"] for d, c in v["distance"].items()
            }
        out["objects"] = sorted({str(r["object_id"]) for r in records})
        out["split"] = first.get("split")
        out["failures"] = {m: v["modes"] for m, v in failure_breakdown(records).items()}
        return out
