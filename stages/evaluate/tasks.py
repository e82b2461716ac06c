"""The evaluation's tasks: which objects, the grid of rollout items, each task's goal and limit.

The objects are ``decompose.split``'s validation or test part (``evaluate.split``), the listed base
objects (their scaled copies are only kept out of training). A task is a (friction, yaw bin,
episode) cell entry; episode ``j`` runs object ``j mod n_objects`` in distance bin
``(j div n_objects) mod n_bins`` (the bins that overlap ``goal_distance``), so the objects and
distance bins are balanced whenever ``episodes_per_cell`` is a multiple of their product. Its
goal comes from the ``evaluate.goal`` seed stream (:mod:`stages.train.streams`), disjoint from
every training stream; its sampling generator from ``evaluate.sample``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch

from stages.evaluate.config import EvaluateConfig
from stages.evaluate.report import FRICTIONS
from stages.relocation.harness import EvaluationError, TaskSpec, sample_goal
from stages.train.reader import SplitError, object_split, stream_rng, stream_seed

__all__ = ["Item", "evaluated_objects", "plan_items", "task_generator", "task_goal", "task_spec"]


class Item(NamedTuple):
    """One rollout work item."""

    method: str
    friction: str  # "A" | "B"
    bin: int  # yaw bin
    episode: int  # index in its (friction, yaw bin) cell
    task: int  # task index (the same for every method)
    object_id: str
    distance_bin: int
    mass_scale: float = 1.0  # the object's mass and inertia scale (stages.evaluate.conditions)
    tactile_noise: float = 0.0  # the planner's tactile noise sigma (stages.evaluate.conditions)


def evaluated_objects(
    cfg: EvaluateConfig, split_section, decompose_dirs: Sequence[Path], objects: Mapping
) -> tuple[str, ...]:
    """The listed objects of the evaluated part of the split (``split_section``:
    ``decompose.split``), each checked to be in the decompose artifact (``objects``).

    Raises:
        EvaluationError: an empty part, an overlapping split, or a listed object missing.
    """
    try:
        object_split(split_section, decompose_dirs)
    except SplitError as exc:
        raise EvaluationError(str(exc)) from None
    listed = tuple(getattr(split_section, cfg.split))
    if not listed:
        raise EvaluationError(
            f"decompose.split.{cfg.split} is empty; evaluate.split={cfg.split} needs objects"
        )
    missing = [o for o in listed if o not in objects]
    if missing:
        raise EvaluationError(
            f"decompose.split.{cfg.split} objects {missing} are not in the decompose artifact; "
            f"valid objects: {sorted(objects)}"
        )
    return listed


def plan_items(cfg: EvaluateConfig, objects: Sequence[str]) -> list[Item]:
    """Every rollout item: methods x frictions x yaw bins x episodes (module docstring)."""
    used = cfg.distance_bins_used
    items = []
    for method in cfg.methods:
        for fi, fric in enumerate(FRICTIONS):
            for b in range(cfg.n_bins):
                for j in range(cfg.episodes_per_cell):
                    task = (fi * cfg.n_bins + b) * cfg.episodes_per_cell + j
                    obj = objects[j % len(objects)]
                    dbin = used[(j // len(objects)) % len(used)]
                    items.append(Item(method, fric, b, j, task, obj, dbin))
    return items


def task_goal(cfg: EvaluateConfig, start: np.ndarray, item: Item) -> np.ndarray:
    """The goal of ``item``'s task (x, y [m], yaw [rad]): its yaw bin, its distance bin's
    overlap with ``goal_distance``, drawn from the ``evaluate.goal`` stream."""
    spec = dataclasses.replace(cfg.task_spec(), goal_distance=cfg.distance_range(item.distance_bin))
    return sample_goal(start, item.bin, spec, stream_rng(cfg.seed, "evaluate.goal", item.task))


def task_generator(cfg: EvaluateConfig, item: Item) -> torch.Generator:
    """The sampling generator of ``item``'s task (placement, then planner)."""
    return torch.Generator().manual_seed(stream_seed(cfg.seed, "evaluate.sample", item.task))


def task_spec(cfg: EvaluateConfig, start: np.ndarray, goal: np.ndarray) -> TaskSpec:
    """The task spec of one rollout: its time limit grows with the goal's distance
    (:meth:`EvaluateConfig.time_limit`)."""
    distance = math.hypot(goal[0] - start[0], goal[1] - start[1])
    return dataclasses.replace(cfg.task_spec(), max_time=cfg.time_limit(distance))
