"""Mask selectors: choose one finger mask per (Task A, Task B) pair from the release statistics.

Selectors are looked up by name (:data:`SELECTORS`, :func:`make_selector`):

- ``heuristic`` (the DexCompose baseline): among masks that release at least ``min_released``
  fingers, the one with the highest retention; ties go to the higher clean-release rate, then
  to more released fingers, then to the smaller mask name.
- ``task_aware``: among masks that release at least ``min_released`` fingers and retain at least
  ``min_retention`` (all such masks if none does), the highest score::

      score = w_retention * retention + w_clean * clean_release
              + w_needs * (fraction of Task B's needed fingers that are released)
              + w_dexterity * (released fingers / all fingers)

  ties as for ``heuristic``. The needed fingers per Task B are a params table
  (``selector.task_b_needs``).
- ``external``: the choice comes from a JSON file ``{"<TaskA>/<TaskB>": "<mask digits>"}``
  written by a person or a language model after reading the prompt files the release stage
  writes (task descriptions, candidate masks and their statistics).
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np

from pipeline.errors import InputError
from stages.held.skills import SKILLS
from stages.release.config import TASK_B, SelectorConfig
from stages.release.masks import MaskError, parse_mask
from stages.release.trials import MaskStats

__all__ = [
    "SELECTORS",
    "ExternalSelector",
    "HeuristicSelector",
    "Selection",
    "SelectorError",
    "TaskAwareSelector",
    "make_selector",
    "pair_key",
    "render_prompt",
]


class SelectorError(InputError):
    """No mask can be selected, or an external choice file is missing, malformed or picks a
    mask the rules exclude (a one-line error for the CLI)."""


class Selection(NamedTuple):
    """A chosen mask.

    Attributes:
        mask: mask digits (1 = preserved for Task A).
        score: the selector's score of it.
        why: one line on how it was chosen.
    """

    mask: str
    score: float
    why: str


def pair_key(task_a: str, task_b: str) -> str:
    """The name of a task pair ("GraspBall/OpenDoor")."""
    return f"{task_a}/{task_b}"


def _eligible(table: Sequence[MaskStats], min_released: int, pair: str) -> list[MaskStats]:
    rows = [s for s in table if s.released_fingers >= min_released]
    if not rows:
        raise SelectorError(
            f"{pair}: no candidate mask releases at least {min_released} fingers "
            f"(candidates: {[s.mask for s in table]})"
        )
    return rows


def _best(rows: Sequence[MaskStats], score) -> MaskStats:
    return sorted(rows, key=lambda s: (-score(s), -s.clean_release, -s.released_fingers, s.mask))[0]


class HeuristicSelector:
    """Maximise retention subject to releasing at least ``min_released`` fingers."""

    name = "heuristic"

    def __init__(self, cfg: SelectorConfig):
        self.min_released = cfg.min_released

    def select(self, task_a: str, task_b: str, table: Sequence[MaskStats]) -> Selection:
        pair = pair_key(task_a, task_b)
        best = _best(_eligible(table, self.min_released, pair), lambda s: s.retention)
        return Selection(
            best.mask,
            best.retention,
            f"highest retention ({best.retention:.2f}) releasing >= {self.min_released} fingers",
        )


class TaskAwareSelector:
    """Score retention, clean release, Task B's needed fingers and residual dexterity."""

    name = "task_aware"

    def __init__(
        self, cfg: SelectorConfig, finger_names: Sequence[str] = ("ff", "mf", "rf", "lf", "th")
    ):
        self.cfg = cfg
        self.finger_names = tuple(finger_names)
        for task, needs in cfg.task_b_needs.items():
            unknown = sorted(set(needs) - set(self.finger_names))
            if unknown:
                raise SelectorError(
                    f"task_b_needs[{task}] names unknown finger(s) {unknown}; "
                    f"fingers: {list(self.finger_names)}"
                )

    def score(self, task_b: str, s: MaskStats) -> float:
        """The documented score of one mask for one Task B."""
        cfg = self.cfg
        needs = cfg.task_b_needs.get(task_b, ())
        released = {f for f, c in zip(self.finger_names, s.mask, strict=True) if c == "0"}
        needs_frac = len(released & set(needs)) / len(needs) if needs else 1.0
        return (
            cfg.w_retention * s.retention
            + cfg.w_clean * s.clean_release
            + cfg.w_needs * needs_frac
            + cfg.w_dexterity * s.released_fingers / len(self.finger_names)
        )

    def select(self, task_a: str, task_b: str, table: Sequence[MaskStats]) -> Selection:
        pair = pair_key(task_a, task_b)
        rows = _eligible(table, self.cfg.min_released, pair)
        good = [s for s in rows if s.retention >= self.cfg.min_retention]
        pool = good or rows
        best = _best(pool, lambda s: self.score(task_b, s))
        note = "" if good else f" (no mask retains >= {self.cfg.min_retention})"
        return Selection(best.mask, self.score(task_b, best), f"highest task-aware score{note}")


class ExternalSelector:
    """Read the choice of a person or language model from a JSON file.

    A relative ``choices_file`` is relative to the repository root (``repo_root``), whatever
    the working directory. Every entry is checked: its key must name a pair of known Task-A
    and Task-B skills (entries for known pairs this run does not test are allowed and unused),
    its mask must be one of the tested candidates and release at least ``min_released``
    fingers, as for every other selector.
    """

    name = "external"

    def __init__(self, cfg: SelectorConfig, repo_root: Path = Path(".")):
        if not cfg.choices_file:
            raise SelectorError(
                "selector.kind=external needs selector.choices_file: a JSON file "
                '{"<TaskA>/<TaskB>": "<mask digits>"}; the release prompts list the candidates'
            )
        self.min_released = cfg.min_released
        self.path = (Path(repo_root) / cfg.choices_file).resolve()
        self.choices = _read_choices(self.path)

    def validate(self, pairs: Sequence[str], candidates: Sequence[str]) -> None:
        """Check the whole file before any trial runs (the release plan calls this).

        Args:
            pairs: the pairs this run chooses masks for ("GraspBall/OpenDoor", ...).
            candidates: the mask digits the trials test.

        Raises:
            SelectorError: an entry names no known pair, a pair of ``pairs`` has no entry, or
                an entry's mask is malformed, untested or releases too few fingers.
        """
        known = {pair_key(a, b) for a in SKILLS for b in TASK_B}
        unknown = sorted(set(self.choices) - known)
        if unknown:
            raise SelectorError(
                f"choice file {str(self.path)!r} names unknown pair {unknown[0]!r}; valid pairs "
                f"of this run: {list(pairs)}"
            )
        for pair in pairs:
            self._check(pair, list(candidates))

    def _check(self, pair: str, candidates: list[str]) -> str:
        if pair not in self.choices:
            raise SelectorError(
                f"choice file {str(self.path)!r} has no entry for {pair!r}; it has "
                f"{sorted(self.choices)}"
            )
        mask = self.choices[pair]
        n = len(candidates[0]) if candidates else 5
        if len(mask) != n and set(mask) <= {"0", "1"}:
            raise SelectorError(
                f"choice file {str(self.path)!r} answers {pair!r} with {mask!r}: {len(mask)} "
                f"digits, but this hand has {n} fingers (one digit each); a file written for "
                "another hand needs this hand's answers, from its release prompts (run release "
                "once with --set release.selector.kind=heuristic), or use the heuristic"
            )
        try:
            parse_mask(mask, n)
        except MaskError as exc:
            raise SelectorError(f"choice file {str(self.path)!r}, {pair!r}: {exc}") from None
        if mask not in candidates:
            raise SelectorError(
                f"choice file {str(self.path)!r} picks {mask!r} for {pair!r}, which was not "
                f"tested; tested masks: {candidates}"
            )
        released = mask.count("0")
        if released < self.min_released:
            eligible = [m for m in candidates if m.count("0") >= self.min_released]
            raise SelectorError(
                f"choice file {str(self.path)!r} picks {mask!r} for {pair!r}, which releases "
                f"{released} finger(s); selector.min_released is {self.min_released}: choose "
                f"one of {eligible}"
            )
        return mask

    def select(self, task_a: str, task_b: str, table: Sequence[MaskStats]) -> Selection:
        stats = {s.mask: s for s in table}
        mask = self._check(pair_key(task_a, task_b), list(stats))
        return Selection(mask, stats[mask].retention, f"external choice from {self.path.name}")


def _read_choices(path: Path) -> dict[str, str]:
    if not path.is_file():
        raise SelectorError(f"choice file {str(path)!r} does not exist; write it from the prompts")
    try:
        raw = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise SelectorError(f"choice file {str(path)!r} is not valid JSON: {exc}") from None
    if not isinstance(raw, dict) or not all(
        isinstance(k, str) and isinstance(v, str) for k, v in raw.items()
    ):
        raise SelectorError(
            f'choice file {str(path)!r} must map "<TaskA>/<TaskB>" to mask digits, e.g. '
            '{"GraspBall/OpenDoor": "00111"}'
        )
    return raw


SELECTORS = {
    "heuristic": HeuristicSelector,
    "task_aware": TaskAwareSelector,
    "external": ExternalSelector,
}
"""Selector classes by name."""


def make_selector(cfg: SelectorConfig, finger_names: Sequence[str], repo_root: Path = Path(".")):
    """The selector ``cfg.kind`` names.

    Raises:
        SelectorError: an unknown kind (lists the valid ones) or a bad external choice file.
    """
    if cfg.kind not in SELECTORS:
        raise SelectorError(f"unknown selector {cfg.kind!r}; valid: {sorted(SELECTORS)}")
    if cfg.kind == "task_aware":
        return TaskAwareSelector(cfg, finger_names)
    if cfg.kind == "external":
        return ExternalSelector(cfg, repo_root)
    return HeuristicSelector(cfg)


def render_prompt(
    task_a: str,
    task_a_description: str,
    task_b: str,
    table: Sequence[MaskStats],
    finger_names: Sequence[str],
    needs: Mapping[str, Sequence[str]],
) -> str:
    """A self-contained Markdown prompt for choosing the mask of one task pair."""
    lines = [
        f"# Finger mask for {task_a} -> {task_b}",
        "",
        f"Task A ({task_a}): {task_a_description}. Task B ({task_b}): {TASK_B[task_b]}.",
        f"Fingers in mask order: {', '.join(finger_names)}. Digit 1 = the finger keeps holding "
        "for Task A; 0 = released to Task B. The wrist always belongs to Task B.",
        f"Fingers Task B is expected to need: {', '.join(needs.get(task_b, ())) or 'none listed'}.",
        "",
        "Residual dexterity: share of the released joints' ranges not blocked by contact at "
        "the end of the trials.",
        "",
        "| mask | retention | clean release | released fingers | released joints | open fraction "
        "| residual dexterity |",
        "|---|---|---|---|---|---|---|",
    ]
    for s in table:
        of = "-" if not np.isfinite(s.open_fraction) else f"{s.open_fraction:.2f}"
        rd = "-" if not np.isfinite(s.residual_dexterity) else f"{s.residual_dexterity:.2f}"
        lines.append(
            f"| {s.mask} | {s.retention:.2f} | {s.clean_release:.2f} | {s.released_fingers} | "
            f"{s.released_joints} | {of} | {rd} |"
        )
    lines += [
        "",
        "Answer by adding to the choice file (JSON) the entry "
        f'"{pair_key(task_a, task_b)}": "<mask digits>".',
    ]
    return "\n".join(lines) + "\n"
