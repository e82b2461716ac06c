"""Finger-ownership masks: the 32 candidates, their names, and expansion to action masks.

A finger mask has one entry per finger (hand finger order, ff mf rf lf th for the Shadow-like
hands): 1 = the finger stays with Task A (it keeps holding), 0 = it is released to Task B. A
mask is named by its digits in finger order ("11001": ff, mf and th hold). Expanded over the
action vector (wrist 6 + finger joint targets), Task A owns the joints of its fingers and Task B
owns every other dimension, the wrist always.
"""

from __future__ import annotations

import itertools
from typing import NamedTuple

import numpy as np

from stages.sim.hand_spec import HandSpec

__all__ = ["ActionMasks", "MaskError", "all_masks", "expand_mask", "mask_name", "parse_mask"]


class MaskError(ValueError):
    """A malformed finger mask."""


class ActionMasks(NamedTuple):
    """Joint-level ownership of the action vector.

    Attributes:
        task_a: action dimensions Task A drives (its preserved fingers).  # (n_action,)
        task_b: action dimensions Task B drives (released fingers and the wrist).  # (n_action,)
    """

    task_a: np.ndarray
    task_b: np.ndarray


def all_masks(n_fingers: int = 5) -> np.ndarray:
    """Every finger mask, from all released (00000) to all preserved (11111).

    Returns:
        (2**n_fingers, n_fingers) bool array in binary-counting order of the names.
    """
    return np.array(list(itertools.product([False, True], repeat=n_fingers)), dtype=bool)


def mask_name(mask) -> str:
    """The digits of a finger mask ("11001")."""
    return "".join("1" if m else "0" for m in np.asarray(mask, dtype=bool).reshape(-1))


def parse_mask(name: str, n_fingers: int = 5) -> np.ndarray:
    """A mask from its digits.

    Raises:
        MaskError: not exactly ``n_fingers`` characters of 0/1.
    """
    if not isinstance(name, str) or len(name) != n_fingers or set(name) - {"0", "1"}:
        raise MaskError(
            f"finger mask must be {n_fingers} digits of 0/1 in finger order (e.g. "
            f"{'1' * (n_fingers - 2)}00), got {name!r}"
        )
    return np.array([c == "1" for c in name], dtype=bool)


def expand_mask(hand: HandSpec, mask) -> ActionMasks:
    """Expand a finger mask to Task-A and Task-B action masks (the wrist is Task B's).

    Args:
        hand: the hand spec.
        mask: one bool per finger (1 = preserved for Task A).  # (F,)
    """
    task_a = hand.finger_mask_to_action_mask(mask, wrist=False)
    return ActionMasks(task_a, ~task_a)
