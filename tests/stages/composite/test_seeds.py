"""Evaluation seeds: their own stream, the same for every row, disjoint from training seeds."""

from __future__ import annotations

import pytest

from pipeline.registry import item_seed
from stages.composite.seeds import (
    SeedOverlapError,
    check_disjoint,
    evaluation_seed,
    training_seeds,
)


def test_seeds_are_pure_32_bit_and_distinct():
    seeds = [evaluation_seed(0, "GraspBall", s) for s in range(8)]
    assert seeds == [evaluation_seed(0, "GraspBall", s) for s in range(8)]
    assert len(set(seeds)) == 8 and all(0 <= s < 2**32 for s in seeds)
    assert not set(seeds) & {evaluation_seed(0, "PickCan", s) for s in range(8)}
    assert evaluation_seed(1, "GraspBall", 0) != evaluation_seed(0, "GraspBall", 0)


def test_the_default_seeds_do_not_meet_the_training_seeds():
    evaluated = [evaluation_seed(1000, a, s) for a in ("GraspBall", "PickCan") for s in range(8)]
    check_disjoint(evaluated, training_seeds(0, [0]))


def test_overlap_with_a_training_seed_is_refused():
    env_seed = item_seed(item_seed(0, 3), 5)
    with pytest.raises(SeedOverlapError, match="training environment's seed"):
        check_disjoint([env_seed & 0xFFFFFFFF], training_seeds(0, [0]))
    with pytest.raises(SeedOverlapError, match=r"seed 7 is also compose.seed"):
        check_disjoint([7], training_seeds(7, [0]))
    # compared on the low 32 bits, as item_rng reads a seed
    with pytest.raises(SeedOverlapError, match="primitives seed"):
        check_disjoint([(1 << 40) + 3], training_seeds(0, [3]))
