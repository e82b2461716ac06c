"""Mask selectors compared on the seed's four pairs: heuristic, task-aware, external chooser.

Each selector of the release stage (:mod:`stages.release.selectors`, the same classes and
rules: ``min_released``, the task-aware weights of ``release.selector``) picks a mask per pair
from the release artifact's per-mask table. The external chooser is a person or a language
model that read the release stage's prompts (``data/release/gathered/prompts/<A>__<B>.md``)
and wrote the JSON choice file ``{"<TaskA>/<TaskB>": "<mask digits>"}``
(``composite.selectors.choices_file``); the file is checked whole before any rollout runs,
with the release stage's one-line errors (unknown pair, missing pair, malformed, untested or
too-few-released mask).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import NamedTuple

from stages.release.reader import (
    ExternalSelector,
    MaskStats,
    SelectorConfig,
    SelectorError,
    all_masks,
    make_selector,
    mask_name,
)

__all__ = ["SELECTOR_KINDS", "Pick", "SelectorError", "picks_by_pair", "select_masks"]

SELECTOR_KINDS = ("heuristic", "task_aware", "external")


class Pick(NamedTuple):
    """One selector's mask for one pair."""

    selector: str
    pair: str
    mask: str
    retention: float
    why: str


def select_masks(
    base: SelectorConfig,
    kinds: Sequence[str],
    pairs: Sequence[str],
    table: Sequence[MaskStats],
    finger_names: Sequence[str],
    choices_file: str,
    repo_root: Path,
) -> list[Pick]:
    """Every selector's mask for every pair (selector-major).

    Args:
        base: the release stage's selector settings (rules and weights); ``kind`` and
            ``choices_file`` are replaced per selector.
        kinds: selectors to compare (:data:`SELECTOR_KINDS`).
        pairs: ``"<TaskA>/<TaskB>"`` names.
        table: the release artifact's per-(skill, mask) statistics.
        finger_names: the hand's fingers in mask order.
        choices_file: the external chooser's JSON file (relative: to ``repo_root``).
        repo_root: the repository root.

    Raises:
        SelectorError: an unknown selector, a bad choice file, or a pair whose Task A the
            table lacks.
    """
    skills = {s.skill for s in table}
    for pair in pairs:
        if pair.split("/")[0] not in skills:
            raise SelectorError(
                f"pair {pair!r}: the release table has no masks of its Task A; it has "
                f"{sorted(skills)}"
            )
    picks: list[Pick] = []
    for kind in kinds:
        if kind not in SELECTOR_KINDS:
            raise SelectorError(f"unknown selector {kind!r}; valid: {list(SELECTOR_KINDS)}")
        cfg = dataclasses.replace(base, kind=kind, choices_file=choices_file)
        selector = make_selector(cfg, finger_names, repo_root)
        if isinstance(selector, ExternalSelector):
            candidates = [mask_name(m) for m in all_masks(len(finger_names))]
            selector.validate(list(pairs), candidates)
        for pair in pairs:
            task_a, task_b = pair.split("/")
            mine = [s for s in table if s.skill == task_a]
            pick = selector.select(task_a, task_b, mine)
            stats = next(s for s in mine if s.mask == pick.mask)
            picks.append(Pick(kind, pair, pick.mask, float(stats.retention), pick.why))
    return picks


def picks_by_pair(picks: Sequence[Pick]) -> Mapping[str, dict[str, str]]:
    """pair -> selector -> mask digits."""
    out: dict[str, dict[str, str]] = {}
    for p in picks:
        out.setdefault(p.pair, {})[p.selector] = p.mask
    return out
