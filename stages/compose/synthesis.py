"""Masked action synthesis, the residual commands, and the paper's rows as switches (issue 28).

API:

- :func:`synthesize` ``a = M_A ⊙ a_A + M_B ⊙ a_B``, computed with ``np.where`` so a side's
  values never reach the other's dimensions (not even a NaN: ``0 * nan`` would); the wrist is
  always Task B's (``M_B`` has it, the release stage's masks say so).
- :func:`blend` the −Mask row's unmasked combination (below).
- :func:`stabilizer_command` ``q = q_hold + β ⊙ clip(u, -1, 1)`` on the preserved joints,
  then clipped into the action range (``q_hold`` lies inside it, so the command stays within
  ``q_hold ± β`` for any input, NaN and inf included: NaN counts as 0).
- :func:`residual_command` ``a_B + β ⊙ clip(u, -1, 1)`` on the dimensions a residual owns.
- :data:`METHODS` name -> :class:`Method`: the switches every row of the paper's table is
  built from, so one harness (:mod:`stages.compose.runtime`) runs them all.

The rows:

==========  ======  ============  ===========  ==========  ==========  =========================
row         masks   finger mask   stabilizer   B residual  transition  notes
==========  ======  ============  ===========  ==========  ==========  =========================
Frozen      no      --            no           --          yes         Task B's base policy
                                                                       writes every dimension
Decomp.     yes     pair's        no (q_hold)  --          yes
FullRes.    no      --            no           full (28)   yes         residual on every dim
Ours-ZS     yes     pair's        yes          --          yes
Ours        yes     pair's        yes          masked      yes
-Finger     yes     11111         yes          masked      yes         Task B keeps the wrist
-Task-A     yes     pair's        no (q_hold)  masked      yes
-Mask       blend   pair's        yes          masked      yes         see :func:`blend`
-Trans.     yes     pair's        yes          masked      no          fixture placed, Task B
                                                                       starts where the hand is
==========  ======  ============  ===========  ==========  ==========  =========================

−Finger ("no finger allocation"): every finger stays with Task A (mask 11111) and Task B keeps
only the wrist; this is the allocation switched off while everything else (stabilizer,
masked residual, transition) stays, so the row measures what releasing fingers buys. (The
other reading, "release nothing but let Task B drive all fingers", is Frozen/FullRes.)

−Mask ("no action masking"): both sides write every finger dimension. The actions are
absolute joint targets, so a plain sum of two targets (each near the joint's angle) would
command roughly twice the angle; the unmasked combination is therefore the equal-weight sum
``a = ½ a_A + ½ a_B`` on every finger dimension, where Task A's side is its whole grasp
(``q_hold`` on every finger, the stabilizer's command on its preserved ones) and Task B's side
is its base action plus its residual; the wrist stays Task B's (Task A commands no wrist
motion). Each side then still pulls every joint, with half authority: interference without
ownership, which is what removing the masks removes.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = [
    "METHODS",
    "Method",
    "blend",
    "get_method",
    "residual_command",
    "stabilizer_command",
    "synthesize",
]


class Method(NamedTuple):
    """The switches of one row.

    Attributes:
        name: row name.
        masked: "mask" (``M_A``/``M_B`` synthesis), "none" (Task B writes every dimension;
            Task A's side only during the transition) or "blend" (−Mask).
        finger_mask: a finger mask overriding the pair's ("11111" for −Finger); "" = pair's.
        stabilizer: the Task-A stabilizer corrects the preserved joints (else ``q_hold``).
        b_residual: "" (none), "masked" (on Task B's dimensions) or "full" (all 28).
        transition: the scripted transition stage between Task A and Task B.
    """

    name: str
    masked: str
    finger_mask: str
    stabilizer: bool
    b_residual: str
    transition: bool


METHODS: dict[str, Method] = {
    m.name: m
    for m in (
        Method("Frozen", "none", "", False, "", True),
        Method("Decomp.", "mask", "", False, "", True),
        Method("FullRes.", "none", "", False, "full", True),
        Method("Ours-ZS", "mask", "", True, "", True),
        Method("Ours", "mask", "", True, "masked", True),
        Method("-Finger", "mask", "11111", True, "masked", True),
        Method("-Task-A", "mask", "", False, "masked", True),
        Method("-Mask", "blend", "", True, "masked", True),
        Method("-Trans.", "mask", "", True, "masked", False),
    )
}
"""Row name -> switches (the paper's main rows, then its ablations)."""


def get_method(name: str) -> Method:
    """The switches of row ``name``.

    Raises:
        ValueError: unknown row (lists the valid ones).
    """
    if name not in METHODS:
        raise ValueError(f"unknown composition method {name!r}; valid: {', '.join(METHODS)}")
    return METHODS[name]


def synthesize(a_a: np.ndarray, a_b: np.ndarray, m_a: np.ndarray, m_b: np.ndarray) -> np.ndarray:
    """``M_A ⊙ a_A + M_B ⊙ a_B`` with disjoint masks, by selection.

    Args:
        a_a: Task A's actions.  # (..., n_action)
        a_b: Task B's actions.  # (..., n_action)
        m_a: Task A's dimensions.  # (n_action,) or (..., n_action) bool
        m_b: Task B's dimensions (disjoint from ``m_a``; together every dimension).

    Raises:
        ValueError: the masks overlap or leave a dimension unowned.
    """
    m_a, m_b = np.asarray(m_a, dtype=bool), np.asarray(m_b, dtype=bool)
    if np.any(m_a & m_b) or not np.all(m_a | m_b):
        raise ValueError("action masks must split the action: disjoint, covering every dim")
    return np.where(m_a, np.asarray(a_a, dtype=np.float64), np.asarray(a_b, dtype=np.float64))


def blend(a_a: np.ndarray, a_b: np.ndarray, n_wrist: int = 6) -> np.ndarray:
    """The −Mask combination: the wrist from ``a_b``, every finger ``½ a_A + ½ a_B``."""
    a_a, a_b = np.asarray(a_a, dtype=np.float64), np.asarray(a_b, dtype=np.float64)
    out = 0.5 * a_a + 0.5 * a_b
    out[..., :n_wrist] = a_b[..., :n_wrist]
    return out


def _unit(u: np.ndarray) -> np.ndarray:
    """A residual in [-1, 1] (NaN -> 0, +-inf -> +-1)."""
    u = np.nan_to_num(np.asarray(u, dtype=np.float64), nan=0.0, posinf=1.0, neginf=-1.0)
    return np.clip(u, -1.0, 1.0)


def stabilizer_command(
    q_hold: np.ndarray, u: np.ndarray, beta: np.ndarray, lo: np.ndarray, hi: np.ndarray
) -> np.ndarray:
    """Preserved-joint targets ``q_hold + β ⊙ clip(u)``, clipped into ``[lo, hi]``.

    Args:
        q_hold: the held targets of the preserved joints (inside ``[lo, hi]``).  # (..., P)
        u: the stabilizer's residuals (any values).  # (..., P)
        beta: per-joint bound [rad] (>= 0).  # (P,)
        lo, hi: the joints' action range.  # (P,)
    """
    q = np.asarray(q_hold, dtype=np.float64) + np.asarray(beta, dtype=np.float64) * _unit(u)
    return np.clip(q, lo, hi)


def residual_command(a: np.ndarray, u: np.ndarray, beta: np.ndarray) -> np.ndarray:
    """``a + β ⊙ clip(u)`` (``β`` is 0 on the dimensions the residual does not own)."""
    return np.asarray(a, dtype=np.float64) + np.asarray(beta, dtype=np.float64) * _unit(u)
