"""The composite stage's work items and their checks against the upstream artifacts.

An item is a chunk of evaluation rollouts ``[start, stop)`` of one Task A, run for each of its
pairs (Task B's) and several rows at once: the Task-A phase (init) of a rollout is the same for
every row and every Task B (same seed, frozen Task A, fixture parked), so it runs once per
rollout and every (pair, row) restores its end state (:mod:`stages.composite.reuse`). Main
items run every row of ``composite.methods`` with the release stage's masks; selector items
also run the selector rows (``composite.selectors``: each selector's mask on the seed's pairs)
of their Task A on the same Task-A phases (``extras``); a selector row whose mask is the
release stage's is the main row itself (copied, not rerun). Items are ordered Task-A-major,
then chunk. A rollout index ``r`` is
evaluation seed ``r // rollouts_per_seed``, rollout ``r % rollouts_per_seed`` of it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

from pipeline.errors import InputError
from stages.composite.config import CompositeConfig

__all__ = ["NEEDS", "CompositeInputError", "Item", "check_residuals", "plan_items", "pairs_of"]

NEEDS = {
    "frozen": (),
    "decomp": (),
    "fullres": ("fullres",),
    "ours_zs": ("stabilizer",),
    "ours": ("stabilizer", "task_b"),
    "no_finger": ("stabilizer_nofinger", "task_b_nofinger"),
    "no_task_a": ("task_b",),
    "no_mask": ("stabilizer", "task_b"),
    "no_trans": ("stabilizer", "task_b"),
}
"""Row -> the residual kinds it runs (the stabilizers: the stabilize stage's; the rest: the
compose stage's). -Finger (mask 11111: every finger Task A's) needs a stabilizer of all 22
finger joints and a wrist-only Task-B residual trained with that mask (the runtime refuses
others): the ``*_nofinger`` kinds, which the study and full profiles train."""


class CompositeInputError(InputError):
    """The upstream artifacts cannot serve the configured rows or pairs."""


class Item(NamedTuple):
    """A chunk of rollouts of one Task A, for its pairs and several rows."""

    task_a: str
    task_b: tuple[str, ...]  # the pairs (task_a, b) the chunk runs
    start: int  # rollout indices [start, stop) (seed-major: s * rollouts_per_seed + k)
    stop: int
    methods: tuple[str, ...]
    selector: str  # "release" (the release stage's masks) or a selector kind
    mask: str  # finger mask digits; "" = the release stage's mask of each pair
    retention: float = -1.0  # a selector item's mask's release retention (-1: main item)
    #: the selector rows run on the same Task-A phases: (task_b, selector, mask, retention)
    extras: tuple[tuple[str, str, str, float], ...] = ()


def pairs_of(cfg: CompositeConfig, compose_cfg) -> list[str]:
    """The evaluated pairs: ``composite.pairs`` or every pair compose trained (Task A major).

    Raises:
        CompositeInputError: a listed pair the compose artifact did not train.
    """
    trained = [f"{a}/{b}" for a in compose_cfg.task_a for b in compose_cfg.task_b]
    if not cfg.pairs:
        return trained
    missing = [p for p in cfg.pairs if p not in trained]
    if missing:
        raise CompositeInputError(
            f"composite.pairs {missing} were not trained by the compose stage; it trained {trained}"
        )
    return list(cfg.pairs)


def check_residuals(methods: Sequence[str], compose_cfg, stabilize_cfg) -> None:
    """Every row's residual kinds are among compose's and stabilize's ``kinds``, and a row
    with a stabilizer has one for every Task A compose trained.

    Raises:
        CompositeInputError: names the row and the kind (or Task A) not trained.
    """
    kinds = set(compose_cfg.kinds) | set(stabilize_cfg.kinds)
    trained = (
        f"compose.kinds is {list(compose_cfg.kinds)}, stabilize.kinds {list(stabilize_cfg.kinds)}"
    )
    for m in methods:
        lacking = [k for k in NEEDS[m] if k not in kinds]
        if lacking:
            raise CompositeInputError(f"row {m} needs residuals {lacking}; {trained}")
        untrained = [a for a in compose_cfg.task_a if a not in stabilize_cfg.task_a]
        if any(k.startswith("stabilizer") for k in NEEDS[m]) and untrained:
            raise CompositeInputError(
                f"row {m} needs the stabilizers of {untrained}; stabilize.task_a is "
                f"{list(stabilize_cfg.task_a)}"
            )


def plan_items(
    cfg: CompositeConfig, pairs: Sequence[str], picks: Sequence, per_pair: int
) -> list[Item]:
    """Items per Task A (chunks of ``chunk_size``) with its selector rows as extras.

    Args:
        cfg: the composite config.
        pairs: the evaluated pairs.
        picks: :class:`stages.composite.selection.Pick` per (selector, pair).
        per_pair: rollouts per pair and row.
    """
    items = []
    by_a: dict[str, list[str]] = {}
    for p in pairs:
        a, b = p.split("/")
        by_a.setdefault(a, []).append(b)
    extras: dict[str, list[tuple[str, str, str, float]]] = {}
    for pick in picks:
        a, b = pick.pair.split("/")
        extras.setdefault(a, []).append((b, pick.selector, pick.mask, float(pick.retention)))
    for a in dict.fromkeys([*by_a, *extras]):
        bs = tuple(by_a.get(a, ()))
        methods = tuple(cfg.methods) if bs else ()
        for start in range(0, per_pair, cfg.chunk_size):
            stop = min(per_pair, start + cfg.chunk_size)
            ex = tuple(extras.get(a, ()))
            items.append(Item(a, bs or (ex[0][0],), start, stop, methods, "release", "", -1.0, ex))
    return items
