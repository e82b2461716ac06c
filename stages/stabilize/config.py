"""Configuration of the stabilize stage (the Task-A stabilizers; frozen dataclasses validated
by field metadata). The defaults are params.yaml's default profile."""

from __future__ import annotations

from dataclasses import dataclass

from pipeline.config import Validated, param
from stages.compose.config import (
    PER_SKILL,
    TASK_A_SKILLS,
    TASK_B_SKILLS,
    EnvParams,
    check_kinds,
    check_skills,
    residual_env,
)
from stages.compose.ppo_params import PPOConfigError, PPOParams

__all__ = ["StabilizeConfig", "StabilizeConfigError", "StabilizerEnvParams", "StabilizerPPO"]


class StabilizeConfigError(PPOConfigError):
    """A stabilize parameter out of range, or an unknown skill or kind."""


@dataclass(frozen=True)
class StabilizerEnvParams(Validated, section="stabilize.env", error=StabilizeConfigError):
    """The stabilizer's environment (stages.compose.residual_envs.StabilizerEnv): its bound
    on the preserved joints, which every later use scales it by (the compose stage's Task-B
    environments, the composite evaluation), its episodes, and the runtime's transition."""

    beta: float = param(
        0.15, "The stabilizer's bound on every preserved joint [rad].", range=(0.0, 2.0)
    )
    episode_steps: int = param(
        40, "Control steps per stabilizer episode (transition + disturbances).", range=(2, 100_000)
    )
    transition_steps: int = param(
        10,
        "Scripted transition steps at an episode's start (compose.env.transition_steps must "
        "equal it: the runtime runs one transition).",
        range=(0, 100_000),
    )

    def check(self) -> None:
        if self.episode_steps <= self.transition_steps:
            raise StabilizeConfigError(
                f"stabilize.env.episode_steps={self.episode_steps} must exceed "
                f"transition_steps={self.transition_steps}"
            )

    def residual_env(self) -> EnvParams:
        """The settings as the residual environments take them."""
        return residual_env(self.beta, self.episode_steps, self.transition_steps)


@dataclass(frozen=True)
class StabilizerPPO(PPOParams, section="stabilize.ppo", error=StabilizeConfigError):
    """PPO of a Task-A stabilizer (one per Task-A skill and kind)."""


@dataclass(frozen=True)
class StabilizeConfig(Validated, section="stabilize", error=StabilizeConfigError):
    """Every parameter of the stabilize stage.

    Work items, in order: per kind of ``kinds`` in :data:`~stages.compose.config.PER_SKILL`
    order, one per ``task_a`` skill; with ``num_shards`` = the item count every shard trains
    one stabilizer.
    """

    task_a: tuple[str, ...] = param(TASK_A_SKILLS, "Task-A (retention) skills.")
    task_b: tuple[str, ...] = param(
        TASK_B_SKILLS,
        "The Task-B skills whose pairs' masks a stabilizer unites (it trains on the union of "
        "their preserved fingers).",
    )
    kinds: tuple[str, ...] = param(
        ("stabilizer",),
        "Stabilizers to train (stabilizer_nofinger, mask 11111: the −Finger row's).",
        choices=PER_SKILL,
    )
    env: StabilizerEnvParams = param(StabilizerEnvParams(), "The stabilizer's environment.")
    ppo: StabilizerPPO = param(StabilizerPPO(), "PPO of the stabilizers (every kind).")
    num_shards: int = param(
        4, "Shards over the stabilizers (one per stabilizer).", range=(1, 10_000)
    )
    seed: int = param(
        0, "Training seed (item k trains with item_seed(seed, k)).", range=(0, 2**31 - 1)
    )

    def check(self) -> None:
        check_skills("stabilize", self.task_a, self.task_b, StabilizeConfigError)
        check_kinds("stabilize", self.kinds, PER_SKILL, StabilizeConfigError)
