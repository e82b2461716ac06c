"""The typed PPO settings of one residual's training (:class:`PPOParams`), apart from the
rsl-rl glue in :mod:`stages.compose.ppo` (which re-exports them) so that the compose config
validates without importing torch or rsl-rl."""

from __future__ import annotations

from dataclasses import dataclass

from pipeline.schema import Validated, param

__all__ = ["PPOConfigError", "PPOParams"]


class PPOConfigError(ValueError):
    """A PPO setting out of range."""


@dataclass(frozen=True)
class PPOParams(Validated, section="compose.ppo", error=PPOConfigError):
    """rsl-rl PPO settings of one residual's training (names follow rsl-rl's config keys)."""

    num_envs: int = param(8, "Environments stepped together.", range=(1, 65_536))
    num_steps_per_env: int = param(
        16, "Steps per environment per iteration (rollout length).", range=(1, 100_000)
    )
    iterations: int = param(3, "PPO iterations (rollouts + updates).", range=(1, 10_000_000))
    hidden_dims: tuple[int, ...] = param(
        (64, 64), "Hidden widths of the actor and critic MLPs.", range=(1, 8192)
    )
    activation: str = param("elu", "MLP activation.", choices=("elu", "relu", "tanh", "selu"))
    init_std: float = param(0.5, "Initial std of the Gaussian actions.", range=(1e-4, 10.0))
    obs_normalization: bool = param(True, "Empirical observation normalization (rsl-rl's).")
    learning_rate: float = param(1e-3, "Initial Adam learning rate.", range=(1e-7, 1.0))
    schedule: str = param(
        "adaptive", "Learning-rate schedule (adaptive: KL-driven).", choices=("adaptive", "fixed")
    )
    desired_kl: float = param(0.01, "Target KL of the adaptive schedule.", range=(1e-6, 1.0))
    num_learning_epochs: int = param(5, "Epochs over each rollout.", range=(1, 100))
    num_mini_batches: int = param(4, "Minibatches per epoch.", range=(1, 4096))
    clip_param: float = param(0.2, "PPO ratio clip.", range=(0.0, 1.0))
    gamma: float = param(0.99, "Discount.", range=(0.0, 1.0))
    lam: float = param(0.95, "GAE lambda.", range=(0.0, 1.0))
    value_loss_coef: float = param(1.0, "Value-loss weight.", range=(0.0, 100.0))
    entropy_coef: float = param(0.0, "Entropy bonus weight.", range=(0.0, 1.0))
    max_grad_norm: float = param(1.0, "Gradient-norm clip.", range=(1e-6, 1e6))
    checkpoint_every: int = param(
        3, "Iterations between resume checkpoints.", range=(1, 10_000_000)
    )
    threads: int = param(1, "Torch threads (results depend on it).", range=(1, 256))

    @property
    def steps_per_iteration(self) -> int:
        """Environment steps per PPO iteration."""
        return self.num_envs * self.num_steps_per_env

    @property
    def total_steps(self) -> int:
        """Environment steps of the whole run."""
        return self.steps_per_iteration * self.iterations

    def check(self) -> None:
        if self.steps_per_iteration % self.num_mini_batches:
            key = f"{type(self)._section}.num_mini_batches"
            raise type(self)._error(
                f"{key}={self.num_mini_batches} must divide num_envs * num_steps_per_env = "
                f"{self.steps_per_iteration}"
            )
