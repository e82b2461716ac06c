"""The rows of the composite evaluation: the paper's baselines, DexCompose and its ablations.

Every row runs through the same harness (the compose runtime, ``stages.compose.runtime``) and
differs only in its switches. The ids are params-friendly; :data:`LABELS` are the paper's row
names as the table prints them.
"""

from __future__ import annotations

__all__ = ["ABLATIONS", "BASELINES", "LABELS", "METHODS", "NOTES", "ORDERING", "label"]

BASELINES = ("frozen", "decomp", "fullres", "ours_zs", "ours")
"""The main comparison, in the paper's order (the issue's expected ordering)."""

ABLATIONS = ("no_finger", "no_task_a", "no_mask", "no_trans")
"""The ablations of the full method."""

METHODS = BASELINES + ABLATIONS
"""Every row id, in table order."""

ORDERING = BASELINES
"""The ordering the issue expects: each row's mean composite success below the next one's."""

LABELS = {
    "frozen": "Frozen",
    "decomp": "Decomp.",
    "fullres": "FullRes.",
    "ours_zs": "Ours-ZS",
    "ours": "Ours",
    "no_finger": "-Finger",
    "no_task_a": "-Task-A",
    "no_mask": "-Mask",
    "no_trans": "-Trans.",
}
"""The paper's row names."""

NOTES = {
    "frozen": "frozen Task A until success, then frozen Task B on the whole action (no masks)",
    "decomp": "masked synthesis of the frozen policies, no residuals",
    "fullres": (
        "no masks: the frozen Task-B policy plus a residual on all 28 dimensions (its own finger "
        "bound, compose.env.beta_fingers_full), no stabilizer"
    ),
    "ours_zs": "masks + Task-A stabilizer, no Task-B residual",
    "ours": "masks + Task-A stabilizer + Task-B residual + transition",
    "no_finger": "Ours without finger allocation (the wrist alone is Task B's)",
    "no_task_a": "Ours without the Task-A stabilizer",
    "no_mask": "Ours without action masking",
    "no_trans": (
        "Ours without the transition stage: the fixture appears and Task B starts at once, "
        "from the held Task-A pose, where a door or microwave fixture can overlap the hand or "
        "the object (docs/experiments.md, composite)"
    ),
}
"""One line per row for the table's legend."""


def label(method: str) -> str:
    """The paper's name of a row id (the id itself when it has none)."""
    return LABELS.get(method, method)
