"""One rollout's inputs, placement and planner (the evaluate stage's per-item setup).

The loaded inputs (models, simulations, clouds, the expert's configurations) are cached per
process. :func:`hand_and_planner` builds a method's placement and planner from its
:class:`~stages.evaluate.methods.MethodSpec`.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import torch

from stages.datasets import EpisodeDataset
from stages.decompose.reader import object_dirs
from stages.evaluate import methods, policies, tasks
from stages.evaluate.conditions import scale_object_mass
from stages.evaluate.config import EvaluateConfig
from stages.evaluate.open_loop import OpenLoopPlan
from stages.policies import load_model
from stages.relocation import planners
from stages.relocation.contact import ContactConfig, planar_yaw
from stages.relocation.geometry import goal_in_start_frame, goal_offset
from stages.relocation.harness import Simulation, Task
from stages.relocation.pinch import PinchFitter
from stages.relocation.placement import PadProjector
from stages.relocation.scripted import scripted_controller
from stages.sim.scene_config import scene_from_config
from stages.sim.surface import object_points
from stages.synthesize.reader import SynthesizeConfig, push_configs
from stages.train.reader import grasp_configs, held_out, model_dirs, stream_rng

__all__ = ["Episode", "episode", "hand_and_planner"]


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
def _simulation(
    contacts_cfg: Any,
    object_xml: str,
    friction: float,
    fps: float,
    tol: float,
    mass_scale: float = 1.0,
):
    table = dataclasses.replace(
        contacts_cfg.table, friction=(friction, *contacts_cfg.table.friction[1:])
    )
    scene = scene_from_config(dataclasses.replace(contacts_cfg, table=table), Path(object_xml))
    if mass_scale != 1.0:  # the heavy condition (mass 1: the model as compiled, untouched)
        scale_object_mass(scene, mass_scale)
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
class Episode:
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


def episode(item: tasks.Item, cfg: EvaluateConfig, up: Mapping) -> Episode:
    """The simulation, task (its goal from the item's seed) and inputs of one rollout item."""
    fric, b, object_id = item.friction, item.bin, item.object_id
    contacts_cfg = up["contacts"].config
    synth_cfg = up["synthesize"].config
    xml = str(object_dirs(up["decompose"].shard_dirs)[object_id] / "object.xml")
    seen = float(contacts_cfg.table.friction[0])
    friction = seen if fric == "A" else cfg.friction_unseen
    sim = _simulation(
        contacts_cfg, xml, friction, synth_cfg.fps, synth_cfg.contact_tolerance, item.mass_scale
    )
    dirs = model_dirs(up["train"].shard_dirs)
    models = _models(tuple((k, str(v)) for k, v in sorted(dirs.items())))
    library, mean_force = _library(
        tuple(str(p) for p in up["synthesize"].shard_dirs),
        held_out(up),
    )
    rest = sim.scene.object_rest_pose
    start = np.array([rest[0], rest[1], float(planar_yaw(rest[3:]))])
    goal = tasks.task_goal(cfg, start, item)
    task = Task(object_id, fric, b, goal, start)
    gen = tasks.task_generator(cfg, item)
    if "contact" in models:
        n_points, height = models["contact"].config.n_points, contacts_cfg.table.height
        points = _points(xml, n_points, tuple(rest), height)
        cloud = _observed_cloud(xml, n_points, rest, height, cfg, item.task)
    else:  # only expert placements (the stage's plan refuses the others without the model)
        points = cloud = np.zeros((0, 3))
    return Episode(
        sim, xml, friction, synth_cfg.fps, task, models, library, mean_force, points, cloud, gen
    )


def _placement(
    method: str, ep: Episode, cfg: EvaluateConfig, up: Mapping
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
            models["contact"], ep.cloud, offset, gen, cfg.contact_temperature, cfg.contact_samples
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


def hand_and_planner(
    method: str, ep: Episode, cfg: EvaluateConfig, up: Mapping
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
