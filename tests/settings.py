"""The small settings the stage tests run on (not a test module).

The config dataclasses' defaults are params.yaml's default profile (checked by
tests/pipeline/test_defaults.py), which takes minutes per stage. Tests that run a stage or
build a config state the small values they rely on through :func:`fast` and :func:`fast_config`
instead of leaning on code defaults; a value given by the test wins.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from pipeline.config import _deep_merge, build_config

__all__ = ["FAST", "fast", "fast_config"]

FAST: dict[str, dict[str, Any]] = {
    # every object trains unless a test splits them (decompose.split: held-out objects are
    # not synthesized)
    "decompose": {"scales": [], "split": {"validation": [], "test": []}},
    "contacts": {"hold_samples": 64, "modes": ["push", "grasp", "hold"]},  # grasp_source contacts
    "synthesize": {
        "configs_per_object": 12,
        "distance": 0.1,
        "yaw_range": 0.0,
        "attempts": 4,
        "pushes_per_config": 1,
    },
    "held_states": {"grasp_source": "contacts"},
    "train": {
        "num_shards": 1,
        "tafonet": {"steps": 150, "batch_size": 16},
        "dexmove": {"demos_per_object": 0, "history_noise": 0.0, "steps": 800},
        "contact": {"steps": 500, "rotations": 1},
    },
    "evaluate": {"episodes_per_cell": 4, "temperature": 1.0, "contact_candidates": 8},
}
"""Per stage: the test-sized values of the settings whose defaults are large."""


def fast(sections: Mapping[str, Mapping[str, Any]]) -> dict[str, dict[str, Any]]:
    """``sections`` (stage -> raw params) over :data:`FAST`, for every stage of either."""
    names = [*FAST, *(n for n in sections if n not in FAST)]
    return {n: _deep_merge(FAST.get(n, {}), sections.get(n, {})) for n in names}


def fast_config(cls: type, section: str, **values: Any) -> Any:
    """Config ``cls`` of stage ``section`` built from :data:`FAST` and ``values``."""
    return build_config(cls, _deep_merge(FAST.get(section, {}), values), section)
