"""The evaluation grid: objects and distance bins balanced, goals in their bins, time limit."""

import json
from collections import Counter

import numpy as np
import pytest

from pipeline.config import load_params
from stages.decompose.reader import TEST_OBJECTS, SplitSection
from stages.evaluate import tasks
from stages.evaluate.config import EvaluateConfig
from stages.relocation.harness import EvaluationError
from tests.stages.train.upstream import REPO

START = np.array([0.1, -0.05, 0.3])


def _study():
    raw = load_params(REPO / "params.yaml", profile="study")["evaluate"]
    return EvaluateConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in raw.items()})


def test_study_grid_balances_objects_and_distance_bins_and_states_the_papers_task():
    cfg = _study()
    assert cfg.split == "test" and cfg.distance_bins_used == (0, 1, 2)
    items = [it for it in tasks.plan_items(cfg, TEST_OBJECTS) if it.method == "closed_loop"]
    per_cell = Counter((it.friction, it.bin, it.object_id, it.distance_bin) for it in items)
    assert set(per_cell.values()) == {cfg.episodes_per_cell // (6 * 3)}  # 4 each
    assert len(per_cell) == 2 * 3 * 6 * 3
    for it in items:  # every goal in its yaw bin and distance bin
        goal = tasks.task_goal(cfg, START, it)
        d = float(np.hypot(*(goal[:2] - START[:2])))
        lo, hi = cfg.distance_range(it.distance_bin)
        assert lo <= d <= hi
        turn = np.degrees(abs(goal[2] - START[2]))
        assert cfg.yaw_bins[it.bin] <= turn <= cfg.yaw_bins[it.bin + 1]
    # the time limit: 3 s + 20 s/m, 12 s at 45 cm
    assert cfg.time_limit(0.45) == pytest.approx(12.0)
    far = next(it for it in items if it.distance_bin == 2)
    goal = tasks.task_goal(cfg, START, far)
    spec = tasks.task_spec(cfg, START, goal)
    assert spec.max_time == pytest.approx(3.0 + 20.0 * np.hypot(*(goal[:2] - START[:2])))
    # the same task for every method
    every = tasks.plan_items(cfg, TEST_OBJECTS)
    by_task = {}
    for it in every:
        by_task.setdefault(it.task, set()).add((it.object_id, it.distance_bin, it.bin))
    assert all(len(v) == 1 for v in by_task.values())


def test_default_grid_keeps_the_short_goals_and_todays_cost():
    cfg = EvaluateConfig()
    assert cfg.distance_bins_used == (0,) and cfg.time_limit(0.09) == cfg.max_time
    n_test = len(tasks.plan_items(cfg, TEST_OBJECTS))
    assert n_test == len(tasks.plan_items(cfg, ("bowl",)))  # six objects: no more rollouts
    assert n_test == len(cfg.methods) * 2 * 3 * cfg.episodes_per_cell
    with pytest.raises(ValueError, match="overlaps none of evaluate.distance_bins"):
        EvaluateConfig(goal_distance=(0.3, 0.4), distance_bins=(0.0, 0.15, 0.3))
    with pytest.raises(ValueError, match="distance_bins"):
        EvaluateConfig(distance_bins=(0.0, 0.3, 0.2))


def _decompose(tmp_path, ids):
    shard = tmp_path / "shard-00000"
    shard.mkdir()
    (shard / "objects.json").write_text(json.dumps({o: {"base_id": o} for o in ids}))
    return [shard], {o: shard / "objects" / o for o in ids}


def test_evaluated_objects_are_the_split_part_checked_against_the_artifact(tmp_path):
    dirs, objects = _decompose(tmp_path, ["bowl", "box", "mouse"])
    split = SplitSection(validation=("bowl",), test=("mouse",))
    assert tasks.evaluated_objects(EvaluateConfig(), split, dirs, objects) == ("bowl",)
    test = EvaluateConfig(split="test")
    assert tasks.evaluated_objects(test, split, dirs, objects) == ("mouse",)
    with pytest.raises(EvaluationError, match=r"split.test objects \['keyboard'\] are not"):
        tasks.evaluated_objects(
            test, SplitSection(validation=(), test=("keyboard",)), dirs, objects
        )
    with pytest.raises(EvaluationError, match="decompose.split.validation is empty"):
        tasks.evaluated_objects(
            EvaluateConfig(), SplitSection(validation=(), test=()), dirs, objects
        )
    with pytest.raises(ValueError, match="evaluate.split"):
        EvaluateConfig(split="train")
