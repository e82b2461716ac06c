"""Evaluation seeds: their own stream, the same for every row, disjoint from training seeds."""

from __future__ import annotations

import pytest

from stages.composite.seeds import SeedOverlapError, check_disjoint, rollout_seed, rollout_seeds


def test_seeds_are_pure_and_distinct():
    seeds = rollout_seeds(0, "GraspBall/OpenDoor", 3, 4)
    assert seeds == rollout_seeds(0, "GraspBall/OpenDoor", 3, 4)
    assert [s for s, _ in seeds] == [0] * 4 + [1] * 4 + [2] * 4
    values = [v for _, v in seeds]
    assert len(set(values)) == len(values)
    other = [v for _, v in rollout_seeds(0, "GraspBall/PushButton", 3, 4)]
    assert not set(values) & set(other)
    assert rollout_seed(1, "GraspBall/OpenDoor", 0, 0) != rollout_seed(
        0, "GraspBall/OpenDoor", 0, 0
    )


def test_overlap_with_a_training_seed_is_refused():
    values = [v for _, v in rollout_seeds(0, "GraspBall/OpenDoor", 2, 2)]
    check_disjoint(values, [("compose.seed", [0, 1, 2])])
    with pytest.raises(SeedOverlapError, match=f"seed {values[1]} is also compose.train"):
        check_disjoint(values, [("compose.seed", [0]), ("compose.train", [values[1]])])
