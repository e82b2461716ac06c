"""Evaluation seeds of the composite rollouts, disjoint from every training and demonstration seed.

Rollout ``k`` of evaluation seed ``s`` runs with the seed :func:`rollout_seed` draws from
``(composite.seed, Task A, s, k)`` on its own stream (the SeedSequence spawn key
:data:`STREAM_KEY`, the CRC-32 of ``"composite.eval"``): the same for every row and for every
pair of that Task A (the Task-A phase is Task A's alone), so rows and pairs are compared on
identical episodes, and independent of shards, chunks and workers. The seeds are
63-bit; :func:`check_disjoint` refuses a plan in which one of them is also a seed the
upstream stages trained or demonstrated with.
"""

from __future__ import annotations

import zlib
from collections.abc import Iterable, Sequence

import numpy as np

from pipeline.errors import InputError

__all__ = [
    "STREAM_KEY",
    "SeedOverlapError",
    "check_disjoint",
    "rollout_seed",
    "rollout_seeds",
    "training_seeds",
]

STREAM_KEY = zlib.crc32(b"composite.eval")
"""The spawn key of the composite evaluation's seed stream."""


class SeedOverlapError(InputError):
    """An evaluation seed is also a training or demonstration seed."""


def rollout_seed(base_seed: int, key: str, seed_index: int, rollout: int) -> int:
    """The 63-bit seed of rollout ``rollout`` of evaluation seed ``seed_index`` of ``key``
    (the pair's Task A)."""
    seq = np.random.SeedSequence(
        [int(base_seed) & 0xFFFFFFFF, zlib.crc32(key.encode()), int(seed_index), int(rollout)],
        spawn_key=(STREAM_KEY,),
    )
    state = seq.generate_state(2)
    return int((int(state[0]) << 31) ^ int(state[1])) & ((1 << 63) - 1)


def rollout_seeds(base_seed: int, key: str, seeds: int, per_seed: int) -> list[tuple[int, int]]:
    """Every (seed index, rollout seed) of ``key`` (a Task A), seed-major."""
    return [(s, rollout_seed(base_seed, key, s, k)) for s in range(seeds) for k in range(per_seed)]


def check_disjoint(
    evaluation: Iterable[int], training: Sequence[tuple[str, Iterable[int]]]
) -> None:
    """Refuse evaluation seeds that are also training or demonstration seeds.

    Args:
        evaluation: the plan's rollout seeds.
        training: (what, seeds) for every upstream use of seeds, e.g.
            ``("compose.seed", [0])``.

    Raises:
        SeedOverlapError: names the first shared seed and what it is used for.
    """
    evaluated = set(int(s) for s in evaluation)
    for what, seeds in training:
        shared = sorted(evaluated & {int(s) for s in seeds})
        if shared:
            raise SeedOverlapError(
                f"composite evaluation seed {shared[0]} is also {what}; change composite.seed "
                "(evaluation seeds must never be training or demonstration seeds)"
            )


def training_seeds(upstream) -> list[tuple[str, list[int]]]:
    """The seeds the upstream stages trained and demonstrated with: the compose stage's seed
    and its items' seeds (``item_seed(compose.seed, k)``, k < 4096: more than any profile's
    residual count), the primitives stage's evaluation and training seeds."""
    from pipeline.registry import item_seed

    compose = upstream["compose"].config
    prim = upstream["primitives"].config
    return [
        ("compose.seed", [compose.seed]),
        ("a compose residual's training seed", [item_seed(compose.seed, k) for k in range(4096)]),
        ("primitives.seed", [prim.seed]),
        ("primitives.train_seed", [prim.training_seed()]),
    ]
