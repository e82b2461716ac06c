"""The release artifact as other stages read it: the per-mask table and each pair's mask.

The release stage's gathered outputs (``data/release/gathered/``) hold ``mask_table.parquet``
(one row per (Task-A skill, finger mask): :class:`~stages.release.trials.MaskStats`) and
``masks/<TaskA>__<TaskB>/mask.json`` (the chosen mask and its joint-level action masks).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq

from pipeline.errors import InputError
from stages.release.trials import MaskStats

__all__ = ["MASK_TABLE", "ReleaseReadError", "load_mask_table", "load_pair_mask"]

MASK_TABLE = "mask_table.parquet"


class ReleaseReadError(InputError):
    """The release artifact lacks its gathered outputs or a pair's mask."""


def _gathered(gathered: Path | None) -> Path:
    if gathered is None or not Path(gathered).is_dir():
        raise ReleaseReadError(
            f"the release artifact has no gathered outputs ({gathered}); run the release stage "
            "to the end (its gather writes mask_table.parquet and masks/)"
        )
    return Path(gathered)


def load_mask_table(gathered: Path | None) -> list[MaskStats]:
    """Every (skill, mask) row of the release table, in the stored order."""
    path = _gathered(gathered) / MASK_TABLE
    if not path.is_file():
        raise ReleaseReadError(f"{path} does not exist; the release gather writes it")
    fields = MaskStats._fields
    rows = []
    for r in pq.read_table(path).to_pylist():
        vals = {k: r[k] for k in fields if k in r}
        for k in ("open_fraction", "residual_dexterity"):
            if vals.get(k) is None:
                vals[k] = math.nan
        rows.append(MaskStats(**vals))
    return rows


def load_pair_mask(gathered: Path | None, task_a: str, task_b: str) -> dict[str, Any]:
    """The mask.json of pair (``task_a``, ``task_b``) (see the release stage)."""
    root = _gathered(gathered) / "masks"
    path = root / f"{task_a}__{task_b}" / "mask.json"
    if not path.is_file():
        have = sorted(p.name for p in root.iterdir()) if root.is_dir() else []
        raise ReleaseReadError(
            f"the release artifact has no mask of pair {task_a}/{task_b}; it has {have}"
        )
    return json.loads(path.read_text())
