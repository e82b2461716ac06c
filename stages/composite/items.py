"""The composite stage's work items and their checks against the upstream artifacts.

An item is a chunk of evaluation rollouts ``[start, stop)`` of one pair, run for several rows
at once: the Task-A phase (init) of a rollout is the same for every row (same seed, frozen Task
A, fixture parked), so it runs once per rollout and every row restores its end state
(:mod:`stages.composite.rollouts`). Main items run every row of ``composite.methods`` with the
release stage's mask; selector items (``composite.selectors``) run the selector rows with one
selector's mask. Items are ordered pair-major, then chunk; selector items follow.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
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
    "no_finger": ("stabilizer", "task_b"),
    "no_task_a": ("task_b",),
    "no_mask": ("stabilizer", "task_b"),
    "no_trans": ("stabilizer", "task_b"),
}
"""Row -> the compose residual kinds it runs."""


class CompositeInputError(InputError):
    """The upstream artifacts cannot serve the configured rows or pairs."""


class Item(NamedTuple):
    """A chunk of rollouts of one pair for several rows."""

    pair: str
    start: int  # rollout indices [start, stop) of the pair (seed-major: s * per_seed + k)
    stop: int
    methods: tuple[str, ...]
    selector: str  # "release" (the release stage's mask) or a selector kind
    mask: str  # finger mask digits; "" = the release stage's mask of the pair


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


def check_residuals(methods: Sequence[str], compose_cfg) -> None:
    """Every row's residual kinds are among compose's ``kinds``.

    Raises:
        CompositeInputError: names the row and the kind compose did not train.
    """
    kinds = set(compose_cfg.kinds)
    for m in methods:
        lacking = [k for k in NEEDS[m] if k not in kinds]
        if lacking:
            raise CompositeInputError(
                f"row {m} needs compose residuals {lacking}; compose.kinds is "
                f"{list(compose_cfg.kinds)}"
            )


def plan_items(
    cfg: CompositeConfig, pairs: Sequence[str], picks: Sequence, per_pair: int
) -> list[Item]:
    """Main items (pair-major, chunks of ``chunk_size``), then the selector items.

    Args:
        cfg: the composite config.
        pairs: the evaluated pairs.
        picks: :class:`stages.composite.selection.Pick` per (selector, pair).
        per_pair: rollouts per pair and row.
    """
    items = []
    for p in pairs:
        for start in range(0, per_pair, cfg.chunk_size):
            stop = min(per_pair, start + cfg.chunk_size)
            items.append(Item(p, start, stop, tuple(cfg.methods), "release", ""))
    for pick in picks:
        for start in range(0, per_pair, cfg.chunk_size):
            stop = min(per_pair, start + cfg.chunk_size)
            items.append(
                Item(pick.pair, start, stop, tuple(cfg.selectors.methods), pick.selector, pick.mask)
            )
    return items


def selector_pairs_known(pairs: Sequence[str], known: Mapping[str, object]) -> None:
    """Every selector pair names skills the upstream artifacts hold."""
    for p in pairs:
        a, b = p.split("/")
        if a not in known or b not in known:
            raise CompositeInputError(
                f"composite.selectors.pairs: {p!r} needs skills the primitives artifact lacks; "
                f"it has {sorted(known)}"
            )
