"""The relocation task: goal sampling per yaw bin, the success criterion, yaw bins."""

import math

import numpy as np
import pytest

from stages.evaluate.policies import required_models
from stages.evaluate.report import aggregate, markdown_table
from stages.relocation.task import (
    EvaluationError,
    TaskSpec,
    goal_errors,
    is_success,
    sample_goal,
    yaw_bin,
)


def test_yaw_bins_and_success_criterion():
    edges = (0.0, 30.0, 60.0, 90.0)
    assert [yaw_bin(x, edges) for x in (0, 29.9, 30, -45, 90)] == [0, 0, 1, 1, 2]
    with pytest.raises(EvaluationError, match="outside the bins"):
        yaw_bin(91, edges)
    cfg = TaskSpec()
    assert is_success(0.019, 9.9, cfg) and not is_success(0.021, 1, cfg)
    assert not is_success(0.001, 10.0, cfg)
    pos, yaw = goal_errors(np.array([0, 0, math.radians(175)]), np.array([0.03, 0.04, -math.pi]))
    assert pos == pytest.approx(0.05) and yaw == pytest.approx(5.0)


def test_sampled_goals_fall_in_their_bin():
    cfg = TaskSpec()
    rng = np.random.default_rng(0)
    start = np.array([0.1, -0.2, 0.3])
    for b in range(cfg.n_bins):
        for _ in range(20):
            g = sample_goal(start, b, cfg, rng)
            _, yaw = goal_errors(start, g)
            assert yaw_bin(yaw, cfg.yaw_bins) == b
            assert cfg.goal_distance[0] <= np.hypot(*(g[:2] - start[:2])) <= cfg.goal_distance[1]


def test_grid_shape_and_unknown_method():
    recs = [
        {
            "method": m,
            "friction": f,
            "bin": b,
            "success": (b == 0),
            "completion_time": 1.0,
            "position_error": 0.01,
            "yaw_error": 5.0,
            "plan_ms": [10.0],
        }
        for m in ("closed_loop", "open_loop")
        for f in ("A", "B")
        for b in range(3)
    ]
    metrics = aggregate(recs, ["closed_loop", "open_loop"], (0, 30, 60, 90))
    cl = metrics["methods"]["closed_loop"]
    assert len(cl["cells"]) == 6 and cl["success_rate"] == pytest.approx(1 / 3)
    assert metrics["targets"]["closed_loop_at_least_80pct"] is False
    table = markdown_table(metrics, (0, 30, 60, 90)).splitlines()
    # each cell: the rate, its Wilson 95 % interval and its rollout count
    assert table[0].count("|") == 13
    assert table[2].startswith("| closed_loop | 100 [21-100] n=1 | 100 [21-100] n=1 | 0 [0-79] n=1")
    with pytest.raises(EvaluationError, match="unknown method"):
        required_models(["closed_loop", "teleport"])
