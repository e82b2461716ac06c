"""The errors of :mod:`stages.policies` (re-exported by :mod:`stages.policies.common`), in a
module without torch, so that config classes (:mod:`stages.policies.settings`,
:mod:`stages.policies.train_config`) validate without importing it."""

from __future__ import annotations

__all__ = ["BatchError", "PolicyConfigError", "PolicyError"]


class PolicyError(ValueError):
    """Base class of every error raised by :mod:`stages.policies`."""


class PolicyConfigError(PolicyError):
    """An invalid model or training configuration value (the message names the key)."""


class BatchError(PolicyError):
    """A batch with a missing key, a wrong shape or a wrong dtype."""
