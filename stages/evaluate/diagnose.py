"""Why rollouts fail: per-rollout diagnostics and one failure mode per failed rollout.

The modes, checked in this order (the first that applies names the failure):

- ``tipped``: the object tipped over;
- ``placement_penetrates``: the placement sinks a hand geom deeper than the penetration limit
  into the object, the table or another hand geom;
- ``placement_miss``: no fingertip is within ``placement_reach`` of the object after placing;
- ``placement_wrong_side``: the fingertips nearest the object would push it more than 60 deg
  away from the goal direction (``alignment`` < 0.5);
- ``no_motion``: the object moved less than ``min_travel``;
- ``wrong_way``: the object ended farther from the goal than it started;
- ``yaw_short``: the position criterion holds at the end, the yaw criterion does not;
- ``position_short``: the object moved toward the goal but not far enough in ``max_time``.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np

from stages.evaluate.config import EvaluateConfig
from stages.relocation.contact import quat_to_mat, rest_up, tilt_cos
from stages.relocation.harness import RolloutResult, Simulation, Task, goal_errors

__all__ = [
    "FAILURE_MODES",
    "Placement",
    "failure_breakdown",
    "failure_mode",
    "max_tilt",
    "placement_report",
    "rollout_diagnostics",
    "rollout_record",
]

FAILURE_MODES = (
    "tipped",
    "placement_penetrates",
    "placement_miss",
    "placement_wrong_side",
    "no_motion",
    "wrong_way",
    "yaw_short",
    "position_short",
)


class Placement(NamedTuple):
    """Kinematic check of a placement (hand at its pose, object at rest)."""

    touching: int  # fingertips within the contact tolerance
    penetration: float  # deepest hand penetration into object or table [m]
    gap: float  # smallest fingertip-object distance [m] (negative: penetrating)
    alignment: float  # cos of the angle between the push the nearest pads afford and the goal
    self_penetration: float = 0.0  # deepest penetration of one hand geom into another [m]


def placement_report(sim: Simulation, hand: np.ndarray, goal: np.ndarray) -> Placement:
    """The kinematic check of placement ``hand`` (wrist 6 + joints) for a planar ``goal``.

    ``alignment`` compares the direction from the fingertips nearest to the object (within
    1 cm of the closest one) to the object's centre, the way a push from them moves it, with
    the direction from the object to the goal: 1 points at the goal, -1 away from it.
    """
    touching, pen = sim.check_placement(hand)
    centre = sim.scene.object_rest_pose[:2]
    cos = sim.push_alignment(hand, np.asarray(goal[:2]) - centre)
    dist = sim.tip_distances(sim._pose_hand(hand))
    return Placement(int(touching), float(pen), float(dist.min()), cos, sim.self_penetration(hand))


def rollout_diagnostics(
    result: RolloutResult, task: Task, fps: float, rest_quat: np.ndarray | None = None
) -> dict[str, float]:
    """Object travel [m], progress toward the goal [m] and in yaw [deg], mean commanded wrist
    speed [m/s], the cosines between the goal direction and the commanded wrist's / the
    object's net planar displacement, and (given the object's rest orientation ``rest_quat``,
    w x y z) ``max_tilt``: the largest tilt [deg] from rest over the recorded frames
    (:func:`max_tilt`; a success may drag the object partly tipped)."""
    pose = result.frames["observation.object_pose_planar"]  # (T, 3)
    p0, _ = goal_errors(pose[0], task.goal)
    y0 = goal_errors(pose[0], task.goal)[1]
    p1, y1 = goal_errors(pose[-1], task.goal)
    wrist = result.frames["action"][:, :2].astype(np.float64)  # commanded wrist xy
    speed = (
        float(np.linalg.norm(np.diff(wrist, axis=0), axis=1).mean() * fps)
        if len(wrist) > 1
        else 0.0
    )
    want = np.asarray(task.goal[:2]) - pose[0, :2]

    def cos(v: np.ndarray) -> float:
        return float(v @ want / max(np.linalg.norm(v) * np.linalg.norm(want), 1e-12))

    return {
        "wrist_alignment": cos(wrist[-1] - wrist[0]),
        "object_alignment": cos(pose[-1, :2] - pose[0, :2]),
        "object_travel": float(np.hypot(*(pose[-1, :2] - pose[0, :2]))),
        "progress": float(p0 - p1),
        "yaw_progress": float(y0 - y1),
        "wrist_speed": speed,
        **({} if rest_quat is None else {"max_tilt": max_tilt(result.frames, rest_quat)}),
    }


def rollout_record(
    task: Task, result: RolloutResult, placement: Placement, diag: Mapping[str, float]
) -> dict[str, Any]:
    """A rollout's row of ``rollouts.csv`` after its method, friction, bin and episode columns
    and before its failure mode: task, outcome, placement and (rounded) diagnostics."""
    goal, start = task.goal, task.start
    return {
        "object_id": task.object_id,
        "goal": [round(float(x), 5) for x in goal],
        "initial_yaw_error": round(float(np.degrees(abs(goal[2] - start[2]))), 3),
        "success": bool(result.success),
        "reason": result.reason,
        "completion_time": round(result.completion_time, 4),
        "position_error": round(result.position_error, 5),
        "yaw_error": round(result.yaw_error, 3),
        "placement_touching": placement.touching,
        "placement_penetration": round(placement.penetration, 5),
        "placement_self_penetration": round(placement.self_penetration, 5),
        "placement_gap": round(placement.gap, 5),
        "placement_alignment": round(placement.alignment, 4),
        **{k: round(v, 5) for k, v in diag.items()},
    }


def max_tilt(frames: Mapping[str, np.ndarray], rest_quat: np.ndarray) -> float:
    """The largest tilt [deg] from the rest orientation ``rest_quat`` (w x y z) over
    ``frames["observation.object_pose"]`` (T, 7: position, quaternion w x y z), as
    :meth:`Simulation.tilt` measures it (:func:`~stages.relocation.contact.tilt_cos`)."""
    up = rest_up(np.asarray(rest_quat, dtype=np.float64))
    quats = np.asarray(frames["observation.object_pose"], dtype=np.float64)[:, 3:7]
    cos = [tilt_cos(quat_to_mat(q / np.linalg.norm(q)), up) for q in quats]
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))).max()) if cos else 0.0


def failure_mode(
    result: RolloutResult,
    placement: Placement,
    diag: Mapping[str, float],
    cfg: EvaluateConfig,
    placement_reach: float = 0.01,
    min_travel: float = 0.005,
) -> str:
    """The failure mode of a rollout (module docstring), or ``"success"``."""
    if result.success:
        return "success"
    if result.reason == "tipped":
        return "tipped"
    if max(placement.penetration, placement.self_penetration) > cfg.penetration_limit:
        return "placement_penetrates"
    if placement.gap > placement_reach:
        return "placement_miss"
    if placement.alignment < 0.5:
        return "placement_wrong_side"
    if diag["object_travel"] < min_travel:
        return "no_motion"
    if diag["progress"] < 0:
        return "wrong_way"
    if result.position_error < cfg.success_position:
        return "yaw_short"
    return "position_short"


def failure_breakdown(records: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Per method: rollouts per failure mode, and mean diagnostics."""
    out: dict[str, Any] = {}
    for m in dict.fromkeys(r["method"] for r in records):
        mine = [r for r in records if r["method"] == m]
        counts = Counter(r.get("failure", "unknown") for r in mine)
        out[m] = {
            "rollouts": len(mine),
            "modes": {k: counts.get(k, 0) for k in ("success", *FAILURE_MODES)},
            "placement_touching_rate": _rate(mine, lambda r: r["placement_touching"] > 0),
            "mean_placement_alignment": _avg(mine, "placement_alignment"),
            "mean_object_travel_m": _avg(mine, "object_travel"),
            "mean_progress_m": _avg(mine, "progress"),
            "mean_yaw_progress_deg": _avg(mine, "yaw_progress"),
            "mean_wrist_speed_m_s": _avg(mine, "wrist_speed"),
            "mean_wrist_alignment": _avg(mine, "wrist_alignment"),
            "mean_object_alignment": _avg(mine, "object_alignment"),
            "mean_max_tilt_deg": _avg(mine, "max_tilt"),
            "mean_max_tilt_deg_success": _avg([r for r in mine if r.get("success")], "max_tilt"),
        }
    return out


def _rate(records: Sequence[Mapping[str, Any]], pred) -> float | None:
    have = [r for r in records if "placement_touching" in r]
    return round(sum(map(pred, have)) / len(have), 4) if have else None


def _avg(records: Sequence[Mapping[str, Any]], key: str) -> float | None:
    vals = [float(r[key]) for r in records if key in r and not math.isnan(float(r[key]))]
    return round(float(np.mean(vals)), 5) if vals else None
