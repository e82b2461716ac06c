"""The composite evaluation's numbers on hand-built rollout records."""

from __future__ import annotations

import pytest
from scipy.stats import binomtest

from stages.composite.report import (
    FAILURE_MODES,
    aggregate,
    composite_success,
    failure_mode,
    mean_over_pairs,
    rate_cell,
    touches,
)
from tests.stages.composite.records import rec


def test_success_is_retention_and_task_b_not_either_alone():
    assert composite_success(rec())
    # Task B done after the object was dropped: a failure (S_B alone would count it)
    assert not composite_success(rec(kept=False, b=True))
    # object kept, Task B not done: a failure (S_A alone would count it)
    assert not composite_success(rec(kept=True, b=False))
    # Task A never succeeded: nothing counts, even if the flags downstream say so
    assert not composite_success(rec(init=False, kept=True, b=True))


def test_failure_mode_is_the_first_stage_that_failed():
    assert failure_mode(rec()) == ""
    assert failure_mode(rec(init=False, trans=False, kept=False, b=False)) == "init_fail"
    assert failure_mode(rec(trans=False, kept=False, b=True)) == "transition_fail"
    assert failure_mode(rec(kept=False, b=True)) == "dropped_during_b"
    assert failure_mode(rec(b=False)) == "b_fail"


def test_rate_cell_uses_the_wilson_interval():
    cell = rate_cell(3, 10)
    ci = binomtest(3, 10).proportion_ci(confidence_level=0.95, method="wilson")
    assert cell["success_rate"] == 0.3
    assert cell["ci95"] == [round(ci.low, 4), round(ci.high, 4)]
    assert rate_cell(0, 0)["success_rate"] is None


def test_mean_over_pairs_is_the_mean_of_pair_rates():
    equal = mean_over_pairs([rate_cell(1, 4), rate_cell(3, 4)])
    assert equal["success_rate"] == 0.5
    assert equal["rollouts"] == 8
    ci = binomtest(4, 8).proportion_ci(confidence_level=0.95, method="wilson")
    assert equal["ci95"] == [round(ci.low, 4), round(ci.high, 4)]
    # unequal counts: the mean of the rates (0.5 and 0.1), not the pooled rate (6/14)
    unequal = mean_over_pairs([rate_cell(5, 10), rate_cell(0, 4), rate_cell(1, 10)])
    assert unequal["success_rate"] == pytest.approx((0.5 + 0.0 + 0.1) / 3, abs=1e-4)
    lo, hi = unequal["ci95"]
    assert lo < unequal["success_rate"] < hi
    # a pair without rollouts is left out of the mean
    assert mean_over_pairs([rate_cell(2, 4), rate_cell(0, 0)])["pairs"] == 1


def test_aggregate_per_pair_mean_and_failure_tally():
    a, b = "GraspBall/OpenDoor", "PickCan/PushButton"
    records = [
        rec(a, "ours"),
        rec(a, "ours", b=False),
        rec(b, "ours"),
        rec(b, "ours", kept=False),  # Task B done, object dropped
        rec(a, "frozen", init=False),
        rec(a, "frozen", trans=False, kept=False),
        rec(b, "frozen", kept=False, b=False),
        rec(b, "frozen", b=False),
    ]
    out = aggregate(records, ["ours", "frozen"], [a, b])
    ours, frozen = out["ours"], out["frozen"]
    assert ours["pairs"][a]["success_rate"] == 0.5
    assert ours["pairs"][b]["success_rate"] == 0.5
    assert ours["pairs"][b]["s_b"] == 1.0  # S_B alone would say 100 %
    assert ours["mean"]["success_rate"] == 0.5
    assert frozen["mean"]["success_rate"] == 0.0
    assert frozen["failures"]["counts"] == {
        "init_fail": 1,
        "transition_fail": 1,
        "dropped_during_b": 1,
        "b_fail": 1,
    }
    assert ours["failures"]["counts"]["dropped_during_b"] == 1
    assert ours["failures"]["counts"]["b_fail"] == 1
    assert set(frozen["failures"]["fractions"]) == set(FAILURE_MODES)
    assert frozen["failures"]["fractions"]["b_fail"] == 0.25


def test_touches_count_held_rollouts_and_the_drops_that_touched_the_fixture():
    records = [
        rec(object_touched="fixture", kept=False),  # dropped during B after touching it
        rec(object_touched="fixture+table", kept=False),  # the same, and the table
        rec(object_touched="table", kept=False),  # dropped, never touched the fixture
        rec(object_touched="fixture"),  # success, touching the fixture
        rec(object_touched=""),  # success, touching nothing
        rec(init=False, object_touched="fixture"),  # not held: not counted
        rec(trans=False, kept=False, object_touched="table"),  # a transition drop
    ]
    t = touches(records)
    assert t["held"] == 6
    assert t["fixture"] == round(3 / 6, 4)  # "fixture+table" counts for both
    assert t["table"] == round(3 / 6, 4)
    assert t["drops"] == 3  # the transition drop is not a drop during B
    assert t["drops_touching_fixture"] == round(2 / 3, 4)
    assert touches([rec(init=False)]) == {
        "held": 0,
        "fixture": None,
        "table": None,
        "drops": 0,
        "drops_touching_fixture": None,
    }
    assert aggregate(records, ["ours"], ["GraspBall/OpenDoor"])["ours"]["touches"] == t
