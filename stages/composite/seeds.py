"""Evaluation seeds of the composite rollouts, disjoint from every training and demonstration seed.

The compose runtime draws rollout ``k`` of base seed ``b`` from ``item_rng(b, k)`` (PCG64 over
``(b & 0xFFFFFFFF, k)``). Evaluation seed ``s`` of a Task A has the 32-bit base
:func:`evaluation_seed` draws from ``(composite.seed, Task A, s)`` on its own stream (the
SeedSequence spawn key :data:`STREAM_KEY`, the CRC-32 of ``"composite.eval"``), and its
``rollouts_per_seed`` rollouts are ``k = 0, 1, ...``. The same seeds serve every row and every
pair of that Task A (the Task-A phase is Task A's alone), so rows and pairs are compared on
identical episodes, independently of shards, chunks and workers.

:func:`check_disjoint` refuses a plan whose base seeds (low 32 bits, what ``item_rng`` uses)
include one the upstream stages trained with (:func:`training_seeds`): ``compose.seed`` and
``stabilize.seed``, every residual's item seed and its environments' seeds
(``item_rng(item_seed(item_seed(seed, k), i), e)``, for k < 64 residuals and i < 256
environments), and the primitives
stage's seeds (whose episodes come from 4-word seed sequences, never ``item_rng``'s 2 words).
"""

from __future__ import annotations

import zlib
from collections.abc import Iterable, Sequence

import numpy as np

from pipeline.errors import InputError
from pipeline.registry import item_seed

__all__ = [
    "STREAM_KEY",
    "SeedOverlapError",
    "check_disjoint",
    "evaluation_seed",
    "training_seeds",
]

STREAM_KEY = zlib.crc32(b"composite.eval")
"""The spawn key of the composite evaluation's seed stream."""

MASK = 0xFFFFFFFF


class SeedOverlapError(InputError):
    """An evaluation seed is also a training or demonstration seed."""


def evaluation_seed(base_seed: int, task_a: str, seed_index: int) -> int:
    """The 32-bit base seed of evaluation seed ``seed_index`` of ``task_a``'s pairs."""
    seq = np.random.SeedSequence(
        [int(base_seed) & MASK, zlib.crc32(task_a.encode()), int(seed_index)],
        spawn_key=(STREAM_KEY,),
    )
    return int(seq.generate_state(1)[0])


def check_disjoint(
    evaluation: Iterable[int], training: Sequence[tuple[str, Iterable[int]]]
) -> None:
    """Refuse evaluation base seeds that are also training or demonstration seeds (compared
    on their low 32 bits).

    Args:
        evaluation: the plan's base seeds.
        training: (what, seeds) for every upstream use of seeds, e.g. ``("compose.seed", [0])``.

    Raises:
        SeedOverlapError: names the first shared seed and what it is used for.
    """
    evaluated = {int(s) & MASK for s in evaluation}
    for what, seeds in training:
        shared = sorted(evaluated & {int(s) & MASK for s in seeds})
        if shared:
            raise SeedOverlapError(
                f"composite evaluation seed {shared[0]} is also {what}; change composite.seed "
                "(evaluation seeds must never be training or demonstration seeds)"
            )


def training_seeds(
    compose_seed: int,
    primitives_seeds: Sequence[int],
    residuals: int = 64,
    envs: int = 256,
    stage: str = "compose",
) -> list[tuple[str, list[int]]]:
    """The upstream seeds (module docstring), labelled for the error message (``stage``: the
    residual-training stage whose ``seed`` ``compose_seed`` is: compose or stabilize)."""
    items = [item_seed(compose_seed, k) for k in range(residuals)]
    env_seeds = [item_seed(items[k], i) for k in range(residuals) for i in range(envs)]
    out = [
        (f"{stage}.seed", [compose_seed]),
        (f"a {stage} residual's item seed", items),
        (f"a {stage} training environment's seed", env_seeds),
    ]
    return out + ([("a primitives seed", list(primitives_seeds))] if primitives_seeds else [])
