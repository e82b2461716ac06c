"""One object's scripted demonstration rollouts (:func:`stages.train.demos.scripted_demos`):
their goals, their start placements (the expert's, one grasp configuration's, or one refitted
the way the evaluation's contact-building method makes it) and the commanded frames recorded.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from stages.relocation.carry import CarryPlanner, grasp_placement, wrist_turn_feasible
from stages.relocation.contact import ContactConfig, planar_yaw
from stages.relocation.geometry import goal_offset, rotate_sample
from stages.relocation.harness import (
    Rollout,
    RolloutResult,
    Simulation,
    Task,
    TaskSpec,
    sample_goal,
)
from stages.relocation.pinch import PinchFitter
from stages.relocation.placement import PadProjector
from stages.relocation.scripted import PINCH_SQUEEZE, scripted_controller
from stages.train.streams import stream_rng

__all__ = ["DemoSettings", "commanded_frames", "fitted_placement", "object_rollouts"]


@dataclass(frozen=True)
class DemoSettings:
    """How many scripted demonstrations of each object, and how they start and run.

    Attributes:
        per_object: rollouts per object (goals cycle through the evaluation's yaw bins).
        seed: base seed; rollout k of an object draws its goal from (seed, k).
        max_time: rollout time limit [s].
        replan_every: frames per scripted chunk.
        fitted_every: every this many rollouts of an object start from a fitted placement
            (:func:`fitted_placement`; 0: never).
        start_grasps: ``best``: pinch rollouts start from the expert's choice of grasp
            configuration (:func:`~stages.relocation.carry.grasp_placement` over all of
            them); ``each``: rollout k of an object from its grasp configuration
            ``(k // yaw bins) mod count`` (every yaw bin sees every configuration), turned
            onto the goal the same way, as :func:`~stages.train.expert.expert_placements`
            turns each one for the contact-building policy.
    """

    per_object: int
    seed: int
    max_time: float = 2.0
    replan_every: int = 2
    fitted_every: int = 0
    start_grasps: str = "best"


def object_rollouts(
    sim: Simulation,
    object_xml: Path,
    object_id: str,
    configs: Sequence[ContactConfig],
    grasps: Sequence[ContactConfig],
    settings: DemoSettings,
) -> Iterator[RolloutResult]:
    """The scripted rollouts of one object (friction A), in order: rollout k relocates it to
    the goal drawn from (seed, k) in yaw bin k mod bins, from its push-mode ``configs`` and
    grasp-mode ``grasps``."""
    s, scene, fps = settings, sim.scene, sim.fps
    ecfg = TaskSpec(max_time=s.max_time, replan_every=s.replan_every)
    rest = scene.object_rest_pose
    start = np.array([rest[0], rest[1], float(planar_yaw(rest[3:]))])
    for k in range(s.per_object):
        b = k % ecfg.n_bins
        goal = sample_goal(start, b, ecfg, stream_rng(s.seed, "demo.goal", k))
        hand, planner, mode = scripted_controller(
            scene, configs, grasps, start, goal, fps, s.replan_every
        )
        if s.start_grasps == "each" and mode == "grasp":
            one = grasp_placement(scene, [grasps[(k // ecfg.n_bins) % len(grasps)]], start, goal)
            if one is not None:
                hand = one
                planner = CarryPlanner(scene, hand, fps, s.replan_every, PINCH_SQUEEZE)
        if s.fitted_every and mode == "grasp" and k % s.fitted_every == s.fitted_every - 1:
            rng = stream_rng(s.seed, "demo.fit", k)
            fitted = fitted_placement(sim, object_xml, hand, goal_offset(start, goal)[0], rng)
            if fitted is not None:
                hand = fitted
                planner = CarryPlanner(scene, hand, fps, s.replan_every, PINCH_SQUEEZE)
        yield Rollout(sim, ecfg).run(Task(object_id, "A", b, goal, start), hand, planner)


def commanded_frames(frames: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """A rollout's frames with the hand state replaced by the commanded one: frame k >= 1
    holds the target executed at frame k - 1, frame 0 the measured placement."""
    f = dict(frames)
    action = f["action"].astype(np.float64)  # (T, 6 + J) targets, the last repeated
    n_wrist = f["observation.wrist"].shape[1]
    first = np.concatenate([f["observation.wrist"][:1], f["observation.finger_joints"][:1]], 1)
    commanded = np.concatenate([first, action[:-1]])
    f["observation.wrist"] = commanded[:, :n_wrist]
    f["observation.finger_joints"] = commanded[:, n_wrist:]
    return f


def fitted_placement(
    sim: Simulation,
    object_xml: Path,
    hand: np.ndarray,
    goal: np.ndarray,
    rng: np.random.Generator,
    turn: float = 0.5,
    shift: float = 0.01,
    penetration_limit: float = 0.005,
) -> np.ndarray | None:
    """A pinch placement as the evaluation's contact-building method makes it, from the
    expert's ``hand``: turned about the object's axis by U(-turn, turn) [rad] and shifted by
    N(0, shift) [m] per axis (a sample's error), aimed along the goal offset ``goal`` (3,) and
    refitted by :class:`~stages.relocation.pinch.PinchFitter`, backed off to
    ``penetration_limit`` [m]; None unless it keeps that limit (into the object, the table or
    one finger into another) and is a pinch whose wrist can make the goal's turn
    (:func:`~stages.evaluate.policies.place_hand`'s first criteria)."""

    scene = sim.scene
    empty = np.zeros((1, 3), np.float32)
    _, _, h = rotate_sample(
        empty,
        np.zeros(3),
        hand,
        float(rng.uniform(-turn, turn)),
        scene.object_rest_pose[:2],
        scene.hand_pos,
    )
    h = np.asarray(h, dtype=np.float64)
    h[:3] += rng.normal(0.0, shift, 3)
    fitter = PinchFitter(PadProjector(scene, object_xml))
    if np.any(goal[:2]):
        h = fitter.aim(h[None], np.asarray(goal[:2], dtype=np.float64))[0]
    out = sim.retreat(fitter.fit(h[None])[0], penetration_limit)
    deepest = max(sim.check_placement(out)[1], sim.self_penetration(out))  # one finger in another
    if deepest > penetration_limit or not fitter.pinch(out).ok:
        return None
    return out if wrist_turn_feasible(out, float(goal[2])) else None
