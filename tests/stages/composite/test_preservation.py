"""Preservation ratios on constructed inputs."""

from __future__ import annotations

import pytest

from stages.composite.preservation import PreservationError, preservation
from tests.stages.composite.records import rec

A, B = "GraspBall/OpenDoor", "PickCan/TurnOnSwitch"
ALONE = {"GraspBall": 1.0, "OpenDoor": 0.8, "PickCan": 0.5, "TurnOnSwitch": 1.0}


def test_ratios_follow_their_definitions():
    records = [
        rec(A, init=False, kept=False, b=False),  # init fail: A side only
        rec(A, kept=False, b=True),  # dropped, Task B done
        rec(A, kept=True, b=False),
        rec(A, kept=True, b=True),
        rec(B, kept=True, b=True),
        rec(B, kept=False, b=False),
    ]
    out = preservation(records, ["ours"], [A, B], ALONE)
    pa = out["methods"]["ours"]["pairs"][A]
    # A side: P(init and kept) = 2/4, over GraspBall alone 1.0
    assert pa["a"] == 0.5
    # B side: P(B | init) = 2/3, over OpenDoor alone 0.8
    assert pa["b"] == pytest.approx((2 / 3) / 0.8, abs=1e-4)
    pb = out["methods"]["ours"]["pairs"][B]
    assert pb["a"] == pytest.approx(0.5 / 0.5)  # 1/2 kept over PickCan alone 0.5
    assert pb["b"] == 0.5
    assert out["methods"]["ours"]["a"] == pytest.approx((0.5 + 1.0) / 2, abs=1e-4)
    assert out["methods"]["ours"]["b"] == pytest.approx(((2 / 3) / 0.8 + 0.5) / 2, abs=1e-4)
    assert out["standalone"]["OpenDoor"] == 0.8


def test_a_missing_or_zero_standalone_rate_is_an_error():
    with pytest.raises(PreservationError, match="no standalone success rate of skill 'PickCan'"):
        preservation([rec(B)], ["ours"], [B], {"TurnOnSwitch": 1.0})
    with pytest.raises(PreservationError, match="never succeeds alone"):
        preservation([rec(B)], ["ours"], [B], {**ALONE, "PickCan": 0.0})
