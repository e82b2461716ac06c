"""Named seed streams: evaluation goals never repeat a training goal."""

import numpy as np
import pytest

from pipeline.config import load_params
from pipeline.registry import item_rng
from stages.decompose.config import DecomposeConfig
from stages.evaluate import tasks
from stages.evaluate.config import EvaluateConfig
from stages.relocation.harness import TaskSpec, sample_goal
from stages.train.config import TrainStageConfig
from stages.train.streams import (
    STREAMS,
    TRAINING_GOAL_STREAMS,
    stream_key,
    stream_rng,
    stream_seed,
)
from tests.stages.train.upstream import REPO

START = np.array([0.0, 0.0, 0.0])


def test_every_stream_has_its_own_key_and_state():
    assert len({stream_key(n) for n in STREAMS}) == len(STREAMS)
    firsts = {n: stream_rng(0, n, 0).random() for n in STREAMS}
    assert len(set(firsts.values())) == len(STREAMS)
    assert item_rng(0, 0).random() not in firsts.values()  # nor the data stages' item_rng
    # a pure function of (seed, name, index)
    assert stream_rng(3, "demo.goal", 5).random() == stream_rng(3, "demo.goal", 5).random()
    assert stream_seed(3, "dagger.sample", 5) == stream_seed(3, "dagger.sample", 5)
    assert stream_seed(3, "dagger.sample", 5) != stream_seed(3, "evaluate.sample", 5)
    with pytest.raises(ValueError, match="unknown seed stream 'demo'; valid"):
        stream_rng(0, "demo", 0)


def _goal_parts(goals):
    """(direction, distance, |yaw turn|) of goals relative to START, rounded to 1e-9."""
    g = np.asarray(goals)
    return (
        set(np.round(np.arctan2(g[:, 1], g[:, 0]), 9)),
        set(np.round(np.hypot(g[:, 0], g[:, 1]), 9)),
        set(np.round(np.abs(g[:, 2]), 9)),
    )


def _training_goals(seed, n, rng_of):
    spec = TaskSpec()  # what demo_rollouts, expert and dagger draw with (default bins, range)
    return [
        sample_goal(START, k % spec.n_bins, spec, rng_of(name, seed, k))
        for name in TRAINING_GOAL_STREAMS
        for k in range(n)
    ]


def test_no_evaluation_goal_repeats_a_training_goal_for_the_default_settings():
    params = load_params(REPO / "params.yaml")
    ecfg, tcfg = EvaluateConfig(**_plain(params["evaluate"])), TrainStageConfig()
    assert tcfg.seed == ecfg.seed == 0  # the defaults: the case the old scheme got wrong
    objects = tuple(DecomposeConfig().split.test)
    items = [it for it in tasks.plan_items(ecfg, objects) if it.method == ecfg.methods[0]]
    assert len(items) == 2 * ecfg.n_bins * ecfg.episodes_per_cell  # every task, once
    evaluation = [tasks.task_goal(ecfg, START, it) for it in items]
    # every index a default run draws, with margin (demos 256 per object, expert placements
    # per configuration, the DAgger round): 4096 per stream
    training = _training_goals(tcfg.seed, 4096, lambda n, s, k: stream_rng(s, n, k))
    direction, distance, yaw = _goal_parts(evaluation)
    t_direction, t_distance, t_yaw = _goal_parts(training)
    assert len(direction) == len(evaluation)  # the evaluation's own goals are all distinct
    assert not direction & t_direction and not distance & t_distance and not yaw & t_yaw
    # the old scheme (item_rng(seed, k) for both) repeats every evaluation translation
    old_train = _training_goals(tcfg.seed, 4096, lambda n, s, k: item_rng(s, k))
    old_eval = [sample_goal(START, it.bin, ecfg.task_spec(), item_rng(0, it.task)) for it in items]
    assert _goal_parts(old_eval)[0] <= _goal_parts(old_train)[0]


def _plain(section):
    out = {}
    for k, v in section.items():
        out[k] = (
            tuple(tuple(x) if isinstance(x, list) else x for x in v) if isinstance(v, list) else v
        )
    return out
