"""The contract between the composite environments and the residual learner.

A :class:`ResidualEnv` is ``num_envs`` environments stepped together whose action is a residual
``u`` in ``[-1, 1]^act_dim``; the environment scales and applies it (``q = q_hold + beta * u``
for the Task-A stabilizer, ``a_B + beta * u`` on the Task-B-owned dimensions for the Task-B
residual), so a learner never needs to know the bounds. Environments auto-reset: after a step
that ends an episode, that environment's row of ``obs`` is the first observation of its next
episode, and ``info["final_obs"]`` holds the observation the ended episode finished on.

A :class:`ResidualPolicy` is what the learner hands back: deterministic (the actor's mean) at
evaluation, batched over environments, on numpy arrays.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np

__all__ = ["ResidualEnv", "ResidualPolicy", "StepResult"]


class StepResult(NamedTuple):
    """One batched step.

    Attributes:
        obs: observations after the step (auto-reset rows: the next episode's first).
            # (N, obs_dim) float32
        reward: rewards of the step.  # (N,) float32
        terminated: the episode ended on a terminal state (object dropped, task done, ...).
            # (N,) bool
        truncated: the episode ended on its time limit (bootstrap from ``final_obs``).
            # (N,) bool
        info: per-environment arrays, every one of length N: the reward terms by name
            (``reward/<term>``), ``success``, ``final_obs`` (N, obs_dim) and whatever else the
            environment reports.
    """

    obs: np.ndarray
    reward: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    info: dict[str, np.ndarray]


@runtime_checkable
class ResidualEnv(Protocol):
    """``num_envs`` environments with a residual action in ``[-1, 1]^act_dim``."""

    num_envs: int
    obs_dim: int
    act_dim: int
    max_episode_steps: int

    def reset(self, seed: int) -> np.ndarray:
        """Start every environment (per-environment streams drawn from ``seed``); return the
        first observations.  # (N, obs_dim) float32"""

    def step(self, action: np.ndarray) -> StepResult:
        """Apply one residual per environment (clipped to ``[-1, 1]``) for one control step.

        Args:
            action: residuals.  # (N, act_dim)
        """


@runtime_checkable
class ResidualPolicy(Protocol):
    """A trained residual: deterministic, batched."""

    obs_dim: int
    act_dim: int

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Residuals in ``[-1, 1]`` for a batch of observations.

        Args:
            obs: observations.  # (N, obs_dim)

        Returns:
            residuals.  # (N, act_dim)
        """
