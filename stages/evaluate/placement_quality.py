"""How good the learned placements are on their own, before any rollout (issue 30).

The learned chain (``closed_loop``) fails mostly at its first step: the contact-building
policy's one sample lands on the wrong side of the object or inside it. This module measures
that step alone, kinematically (hand posed, object at rest, no physics step), so placement
changes can be compared in seconds instead of full rollouts:

- :func:`placement_verdict`: one placement judged against :class:`QualityThresholds`: pads on
  the surface (a fingertip's signed distance to the object within ``surface``), penetration
  (hand into object or table, or one hand geom into another) within ``penetration``, on the
  pushing side (the push the nearest pads afford within 60 deg of the goal direction:
  ``alignment`` >= 0.5, :func:`~stages.evaluate.diagnose.placement_report`);
- :func:`quality_summary`: the rates over many placements, each with its 95 % Wilson interval;
- :func:`sample_placements` / :func:`task_placements`: ``n`` samples of the contact policy for
  one evaluation task, from the task's observed cloud and goal and the task's own sampling
  stream (sample 0 is exactly the placement ``closed_loop`` rolls out).

``python -m benchmarks.placement`` runs it over the evaluation grid's tasks.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from stages.evaluate import episode as episodes
from stages.evaluate.config import EvaluateConfig
from stages.evaluate.diagnose import failure_mode, placement_report, rollout_diagnostics
from stages.evaluate.policies import learned_placement
from stages.evaluate.report import wilson_interval
from stages.evaluate.tasks import Item, plan_items, task_spec
from stages.relocation.geometry import goal_offset
from stages.relocation.harness import Rollout, Simulation

__all__ = [
    "QualityThresholds",
    "placement_verdict",
    "quality_summary",
    "sample_placements",
    "closed_loop_rollout",
    "grid_tasks",
    "task_placements",
]


@dataclass(frozen=True)
class QualityThresholds:
    """What a good placement is.

    Attributes:
        surface: a pad is on the surface when its fingertip's signed distance to the object is
            at most this [m] (and it penetrates by at most ``penetration``).
        min_pads: pads on the surface a good placement needs.
        penetration: deepest allowed penetration of the hand into object or table, or of one
            hand geom into another [m] (evaluate's ``penetration_limit``).
        alignment: smallest cosine between the push the nearest pads afford and the goal
            direction (0.5: within 60 deg; the failure mode ``placement_wrong_side`` below).
    """

    surface: float = 0.005
    min_pads: int = 2
    penetration: float = 0.005
    alignment: float = 0.5

    def __post_init__(self) -> None:
        if self.surface <= 0 or self.penetration < 0 or self.min_pads < 1:
            raise ValueError(
                f"thresholds need surface > 0, penetration >= 0, min_pads >= 1; got {self}"
            )
        if not -1.0 <= self.alignment <= 1.0:
            raise ValueError(f"alignment must lie in [-1, 1], got {self.alignment}")


def placement_verdict(
    sim: Simulation, hand: np.ndarray, goal: np.ndarray, th: QualityThresholds
) -> dict[str, Any]:
    """One placement ``hand`` (wrist 6 + joints) judged for the planar ``goal`` (x, y, yaw):
    pads on the surface, penetration, alignment and the three criteria (module docstring)."""
    hand = np.asarray(hand, dtype=np.float64)
    rep = placement_report(sim, hand, goal)
    dist = sim.tip_distances(sim._pose_hand(hand))  # signed, per fingertip [m]
    on = (dist <= th.surface) & (dist >= -th.penetration)
    pen = max(rep.penetration, rep.self_penetration)
    contact = int(on.sum()) >= th.min_pads
    clean = pen <= th.penetration
    side = rep.alignment >= th.alignment
    return {
        "pads_on": int(on.sum()),
        "pads": len(dist),
        "penetration": float(pen),
        "alignment": float(rep.alignment),
        "contact": bool(contact),
        "clean": bool(clean),
        "right_side": bool(side),
        "good": bool(contact and clean and side),
    }


def quality_summary(verdicts: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Rates of good placements and of each criterion over ``verdicts``, each with its 95 %
    Wilson interval, and the mean fraction of pads on the surface."""
    n = len(verdicts)
    out: dict[str, Any] = {"placements": n}
    for key in ("good", "contact", "clean", "right_side"):
        k = sum(bool(v[key]) for v in verdicts)
        lo, hi = wilson_interval(k, n) if n else (0.0, 0.0)
        out[key] = {"count": k, "rate": k / n if n else 0.0, "ci95": [lo, hi]}
    out["pads_on_fraction"] = (
        float(np.mean([v["pads_on"] / v["pads"] for v in verdicts])) if n else 0.0
    )
    return out


def sample_placements(
    policy,
    cloud: np.ndarray,
    goal_rel: np.ndarray,
    n: int,
    generator: torch.Generator,
    temperature: float = 1.0,
    samples: int = 1,
) -> np.ndarray:
    """``n`` placements of the contact policy for one observed ``cloud`` (P, 3) and goal offset
    ``goal_rel`` (3,), drawn one after another from ``generator`` as
    :func:`~stages.evaluate.policies.learned_placement` draws one (each the best scored of
    ``samples``).  # (n, 6 + J)"""
    return np.stack(
        [
            learned_placement(policy, cloud, goal_rel, generator, temperature, samples)
            for _ in range(n)
        ]
    )


def task_placements(
    item: Item,
    cfg: EvaluateConfig,
    up: Mapping[str, Any],
    n: int,
    th: QualityThresholds,
    expert: bool = False,
    rollout: bool = False,
) -> dict[str, Any]:
    """The verdicts of ``n`` learned placements (and, with ``expert``, of the scripted
    expert's privileged placement) for evaluation item ``item``'s task: its observed cloud,
    goal and sampling stream, as the evaluate stage builds them (sample 0 is the one
    ``closed_loop`` uses). With ``rollout`` also ``closed_loop``'s rollout of the task, as the
    evaluate stage runs it (its success and failure mode)."""
    ep = episodes.episode(item, cfg, up)
    offset = goal_offset(ep.task.start, ep.task.goal)[0].astype(np.float32)
    hands = sample_placements(
        ep.models["contact"],
        ep.cloud,
        offset,
        n,
        ep.gen,
        cfg.contact_temperature,
        cfg.contact_samples,
    )
    out: dict[str, Any] = {
        "task": item.task,
        "object_id": item.object_id,
        "learned": [placement_verdict(ep.sim, h, ep.task.goal, th) for h in hands],
    }
    if expert:
        hand, _ = episodes.hand_and_planner("scripted", ep, cfg, up)
        out["expert"] = placement_verdict(ep.sim, hand, ep.task.goal, th)
    if rollout:
        out.update(closed_loop_rollout(item, cfg, up))
    return out


def closed_loop_rollout(item: Item, cfg: EvaluateConfig, up: Mapping[str, Any]) -> dict[str, Any]:
    """``closed_loop``'s rollout of ``item``'s task exactly as the evaluate stage runs it (a
    fresh episode: the same placement sample and planner noise): success and failure mode."""
    item = item._replace(method="closed_loop")
    ep = episodes.episode(item, cfg, up)
    hand, planner = episodes.hand_and_planner("closed_loop", ep, cfg, up)
    spec = task_spec(cfg, ep.task.start, ep.task.goal)
    result = Rollout(ep.sim, spec).run(ep.task, hand, planner)
    diag = rollout_diagnostics(result, ep.task, ep.fps, ep.sim.scene.object_rest_pose[3:])
    mode = failure_mode(result, placement_report(ep.sim, hand, ep.task.goal), diag, cfg)
    return {"success": bool(result.success), "failure": mode}


def grid_tasks(cfg: EvaluateConfig, objects: Sequence[str]) -> list[Item]:
    """One item per task of the evaluation grid (its ``closed_loop`` items)."""
    return plan_items(dataclasses.replace(cfg, methods=("closed_loop",)), objects)
