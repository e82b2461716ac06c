"""How a residual is named and laid out in a shard (the compose and stabilize artifacts alike;
re-exported by :mod:`stages.compose.reader`)."""

from __future__ import annotations

from pipeline.errors import InputError
from stages.compose.config import KINDS, PER_SKILL

__all__ = ["RESIDUALS_DIR", "SUMMARY_FILE", "ComposeArtifactError", "residual_name"]

RESIDUALS_DIR = "residuals"
SUMMARY_FILE = "summary.json"


class ComposeArtifactError(InputError):
    """The compose artifact lacks a residual (names the ones it has), or a bad residual name."""


def residual_name(kind: str, task_a: str, task_b: str | None = None) -> str:
    """A residual's directory name (``stabilizer__GraspBall``, ``task_b__GraspBall__OpenDoor``)."""
    if kind not in KINDS:
        raise ComposeArtifactError(f"unknown residual kind {kind!r}; valid: {', '.join(KINDS)}")
    if (kind in PER_SKILL) != (task_b is None):
        need = "no Task B" if kind in PER_SKILL else "a Task B"
        raise ComposeArtifactError(f"a {kind} residual takes {need}, got task_b={task_b!r}")
    return "__".join([kind, task_a] + ([task_b] if task_b else []))
