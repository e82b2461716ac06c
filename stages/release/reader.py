"""The release artifact as other stages read it (the release stage's public reader).

The gathered release artifact holds one ``masks/<TaskA>__<TaskB>/mask.json`` per task pair
(:func:`stages.release.stage.finalize`): the chosen finger mask and its joint-level action
masks over the hand's action layout. :func:`load_pair_mask` reads and checks one against the
hand it will drive; :func:`load_mask_table` reads ``mask_table.parquet``, the per-(skill, mask)
statistics every selector chooses from; the composite stage's selector comparison runs the
release stage's own selectors (:func:`make_selector`, :class:`ExternalSelector`) on it, re-exported
here with the mask helpers, as other stages import nothing else of ``stages.release``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pyarrow.parquet as pq

from pipeline.errors import InputError
from stages.release.config import SelectorConfig
from stages.release.masks import MaskError, all_masks, expand_mask, mask_name, parse_mask
from stages.release.selectors import ExternalSelector, SelectorError, make_selector
from stages.release.trials import MaskStats
from stages.sim.hand_spec import HandSpec

__all__ = [
    "ExternalSelector",
    "MaskStats",
    "SelectorConfig",
    "SelectorError",
    "all_masks",
    "expand_mask",
    "make_selector",
    "mask_name",
    "parse_mask",
    "MASKS_DIR",
    "MASK_TABLE",
    "MaskFileError",
    "PairMask",
    "load_mask_table",
    "load_pair_mask",
    "mask_path",
]

MASKS_DIR = "masks"
MASK_TABLE = "mask_table.parquet"


class MaskFileError(InputError):
    """A missing or malformed mask.json (one line: which file, what is wrong)."""


class PairMask(NamedTuple):
    """The chosen ownership of one task pair.

    Attributes:
        task_a: Task-A skill.
        task_b: Task-B skill.
        mask: finger mask digits in finger order (1 = preserved for Task A).
        task_a_action: action dimensions Task A owns.  # (n_action,) bool
        task_b_action: action dimensions Task B owns (the wrist always).  # (n_action,) bool
        selector: the selector that chose it.
    """

    task_a: str
    task_b: str
    mask: str
    task_a_action: np.ndarray
    task_b_action: np.ndarray
    selector: str


def mask_path(gathered: Path, task_a: str, task_b: str) -> Path:
    """Where a pair's mask.json lies in the gathered release artifact."""
    return Path(gathered) / MASKS_DIR / f"{task_a}__{task_b}" / "mask.json"


def load_pair_mask(gathered: Path, task_a: str, task_b: str, hand: HandSpec) -> PairMask:
    """One pair's mask, checked against ``hand``: the layout must be the hand's action layout
    and the action masks the expansion of the finger mask.

    Raises:
        MaskFileError: the file is missing, not JSON, or its layout/masks do not fit ``hand``.
    """
    path = mask_path(gathered, task_a, task_b)
    if not path.is_file():
        raise MaskFileError(
            f"no mask of pair {task_a}+{task_b}: {path} does not exist (run the release stage "
            "with both skills)"
        )
    try:
        doc = json.loads(path.read_text())
        layout = tuple(doc["action_layout"])
        finger_mask = parse_mask(doc["mask"], len(hand.fingers))
        a = np.asarray(doc["task_a_action_mask"], dtype=int).astype(bool)
        b = np.asarray(doc["task_b_action_mask"], dtype=int).astype(bool)
    except (OSError, ValueError, KeyError, TypeError, MaskError) as exc:
        raise MaskFileError(f"{path}: malformed mask file ({str(exc).splitlines()[0]})") from None
    if layout != tuple(hand.action_layout()):
        raise MaskFileError(
            f"{path}: action_layout has {len(layout)} entries {list(layout[:3])}..., not the "
            f"{hand.name} hand's {hand.n_action} ({list(hand.action_layout()[:3])}...)"
        )
    want = expand_mask(hand, finger_mask)
    if not (np.array_equal(a, want.task_a) and np.array_equal(b, want.task_b)):
        raise MaskFileError(
            f"{path}: task_a/task_b_action_mask are not the expansion of mask {doc['mask']!r} "
            f"over the {hand.name} hand (Task B must own the wrist and every released joint)"
        )
    return PairMask(task_a, task_b, doc["mask"], a, b, str(doc.get("selector", "")))


def load_mask_table(gathered: Path) -> list[MaskStats]:
    """Every (skill, mask) row of the gathered release table, in the stored order.

    Raises:
        MaskFileError: the table is missing.
    """
    path = Path(gathered) / MASK_TABLE
    if not path.is_file():
        raise MaskFileError(f"{path} does not exist (the release stage's gather writes it)")
    rows = []
    for r in pq.read_table(path).to_pylist():
        vals = {k: r[k] for k in MaskStats._fields if k in r}
        for k in ("open_fraction", "residual_dexterity"):
            if vals.get(k) is None:
                vals[k] = math.nan
        rows.append(MaskStats(**vals))
    return rows
