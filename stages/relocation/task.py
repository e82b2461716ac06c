"""What a relocation task is: the task, its parameters, goal sampling and the success criterion.

The paper's criterion: a rollout succeeds when the object is within ``success_position`` of the
goal position and ``success_yaw`` of the goal yaw; goals are drawn at a distance in
``goal_distance`` with an initial yaw error from one of the ``yaw_bins``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

__all__ = [
    "PINCH_SQUEEZE",
    "EvaluationError",
    "Task",
    "TaskSpec",
    "goal_errors",
    "is_success",
    "sample_goal",
    "yaw_bin",
]


PINCH_SQUEEZE = 0.25
"""The scripted controller's finger closing past a pinch placement [rad], the same for every
object (:mod:`stages.relocation.scripted` re-exports it). The scripted controller is also the
demonstrator of the learned policies, and they do not know an object's
mass: a squeeze by mass (:func:`~stages.relocation.carry.squeeze_for`, 0.05 rad for a 16 g
stick to 0.31 rad for the 0.41 kg can) left them averaging the training objects' squeezes,
far too little for a heavy held-out object (it slid out of the pinch and tipped). One value
that carries every catalog object works as well for the reference (the six pinch objects, 4
rollouts per friction x yaw cell: 96 % at 0.25 rad, 94 % at 0.3, 95 % by mass; at 0.35 the
stick is flicked away)."""


class EvaluationError(ValueError):
    """Bad evaluation input (unknown method, missing model or object); the message says which."""


@dataclass(frozen=True)
class TaskSpec:
    """What a relocation task is and when a rollout ends (the evaluate stage's params).

    Attributes:
        yaw_bins: edges of the initial yaw-error bins [deg].
        goal_distance: range of the goal's distance from the start [m].
        success_position: success: final position error below [m].
        success_yaw: success: final yaw error below [deg].
        settle_time: hold time after placing the hand [s].
        max_time: rollout time limit [s].
        max_tilt: a rollout fails once the object tilts more [deg].
        replan_every: frames between re-plans.
    """

    yaw_bins: tuple[float, ...] = (0.0, 30.0, 60.0, 90.0)
    goal_distance: tuple[float, float] = (0.05, 0.09)
    success_position: float = 0.02
    success_yaw: float = 10.0
    settle_time: float = 0.1
    max_time: float = 2.0
    max_tilt: float = 30.0
    replan_every: int = 2

    @property
    def n_bins(self) -> int:
        """Number of yaw bins."""
        return len(self.yaw_bins) - 1


class Task(NamedTuple):
    """One relocation task."""

    object_id: str
    friction: str  # "A" (seen) or "B" (unseen)
    bin_index: int
    goal: np.ndarray  # (3,) goal object pose, world (x, y [m], yaw [rad])
    start: np.ndarray  # (3,) start object pose, world


def yaw_bin(yaw_error_deg: float, edges: tuple[float, ...]) -> int:
    """Index of the bin ``[edges[i], edges[i+1])`` holding ``|yaw_error_deg|`` (last one closed).

    Raises:
        EvaluationError: if the error lies outside every bin.
    """
    a = abs(float(yaw_error_deg))
    for i, (lo, hi) in enumerate(zip(edges[:-1], edges[1:], strict=True)):
        if lo <= a < hi or (i == len(edges) - 2 and a == hi):
            return i
    raise EvaluationError(f"yaw error {a} deg lies outside the bins {list(edges)}")


def goal_errors(pose: np.ndarray, goal: np.ndarray) -> tuple[float, float]:
    """Position error [m] and absolute yaw error [deg] of a planar pose to the goal."""
    pos = float(np.hypot(goal[0] - pose[0], goal[1] - pose[1]))
    yaw = math.degrees(abs(math.atan2(math.sin(goal[2] - pose[2]), math.cos(goal[2] - pose[2]))))
    return pos, yaw


def is_success(position_error: float, yaw_error: float, cfg: TaskSpec) -> bool:
    """The paper's criterion: position error < ``success_position`` and yaw < ``success_yaw``."""
    return position_error < cfg.success_position and yaw_error < cfg.success_yaw


def sample_goal(
    start: np.ndarray, bin_index: int, cfg: TaskSpec, rng: np.random.Generator
) -> np.ndarray:
    """A goal: a random planar direction at a distance in ``goal_distance``, yaw from the bin.

    Returns:
        (x, y [m], yaw [rad]) in the world.  # (3,)
    """
    if not 0 <= bin_index < cfg.n_bins:
        raise EvaluationError(f"yaw bin {bin_index} out of range 0..{cfg.n_bins - 1}")
    lo, hi = cfg.yaw_bins[bin_index], cfg.yaw_bins[bin_index + 1]
    direction = rng.uniform(-math.pi, math.pi)
    dist = rng.uniform(*cfg.goal_distance)
    dyaw = math.radians(rng.uniform(lo, hi)) * rng.choice([-1.0, 1.0])
    return np.array(
        [
            start[0] + dist * math.cos(direction),
            start[1] + dist * math.sin(direction),
            start[2] + dyaw,
        ]
    )
