"""Configuration of the compose stage (residual training; frozen dataclasses validated by field
metadata). The defaults are params.yaml's default profile."""

from __future__ import annotations

from dataclasses import dataclass

from pipeline.config import Validated, param
from stages.compose.ppo_params import PPOConfigError, PPOParams
from stages.held.skills import SKILLS

__all__ = [
    "KINDS",
    "NO_FINGER_MASK",
    "PER_SKILL",
    "ComposeConfig",
    "ComposeConfigError",
    "EnvParams",
    "FullResPPO",
    "StabilizerPPO",
    "TaskBPPO",
    "TASK_A_SKILLS",
    "TASK_B_SKILLS",
]

TASK_A_SKILLS = ("GraspBall", "PickStick", "PickCan", "PourMug")
TASK_B_SKILLS = ("OpenDoor", "PushButton", "OpenMicrowave", "TurnOnSwitch")
KINDS = ("stabilizer", "task_b", "fullres", "stabilizer_nofinger", "task_b_nofinger")
"""The residuals the stage trains: the Task-A stabilizer (one per Task-A skill), the masked
Task-B residual and the unmasked FullRes. residual (one per pair each), and the −Finger row's
pair (no finger allocation: mask 11111, every finger Task A's): its stabilizer on all finger
joints (one per Task-A skill) and its wrist-only Task-B residual (one per pair)."""
PER_SKILL = ("stabilizer", "stabilizer_nofinger")
"""The kinds trained once per Task-A skill (the others: once per pair)."""
NO_FINGER_MASK = "11111"


class ComposeConfigError(PPOConfigError):
    """A compose parameter out of range, or an unknown skill or kind."""


@dataclass(frozen=True)
class EnvParams(Validated, section="compose.env", error=ComposeConfigError):
    """The residual environments' settings (stages.compose.residual_envs, .task_b_env; the
    bounds are stages.compose.runtime.ResidualBounds). Recorded in every residual's meta, so
    an evaluation scales and runs it as trained."""

    beta: float = param(
        0.15, "The stabilizer's bound on every preserved joint [rad].", range=(0.0, 2.0)
    )
    beta_wrist_translation: float = param(
        0.02, "The Task-B residual's bound on the wrist slides [m].", range=(0.0, 1.0)
    )
    beta_wrist_rotation: float = param(
        0.1, "The Task-B residual's bound on the wrist rotations [rad].", range=(0.0, 2.0)
    )
    beta_fingers: float = param(
        0.2, "The Task-B residual's bound on finger joints [rad].", range=(0.0, 2.0)
    )
    stabilizer_episode_steps: int = param(
        40, "Control steps per stabilizer episode (transition + disturbances).", range=(2, 100_000)
    )
    task_b_episode_steps: int = param(
        40, "Control steps per Task-B episode (0: the skill's own time limit).", range=(0, 100_000)
    )
    transition_steps: int = param(
        10, "Scripted transition steps at an episode's start.", range=(0, 100_000)
    )

    def check(self) -> None:
        for key in ("stabilizer_episode_steps", "task_b_episode_steps"):
            steps = getattr(self, key)
            if steps and steps <= self.transition_steps:
                raise ComposeConfigError(
                    f"compose.env.{key}={steps} must exceed transition_steps="
                    f"{self.transition_steps}"
                )


@dataclass(frozen=True)
class StabilizerPPO(PPOParams, section="compose.stabilizer", error=ComposeConfigError):
    """PPO of a Task-A stabilizer (one per Task-A skill)."""


@dataclass(frozen=True)
class TaskBPPO(PPOParams, section="compose.task_b_ppo", error=ComposeConfigError):
    """PPO of a Task-B residual (one per pair)."""


@dataclass(frozen=True)
class FullResPPO(PPOParams, section="compose.fullres", error=ComposeConfigError):
    """PPO of a FullRes. residual (one per pair; every action dimension, no masks)."""


@dataclass(frozen=True)
class ComposeConfig(Validated, section="compose", error=ComposeConfigError):
    """Every parameter of the compose stage.

    Work items, in order: per kind of ``kinds`` in :data:`KINDS` order, one item per Task-A
    skill (the stabilizers) or per pair (``task_a`` x ``task_b``, Task A major); with
    ``num_shards`` = the item count every shard trains one residual.
    """

    task_a: tuple[str, ...] = param(TASK_A_SKILLS, "Task-A (retention) skills.")
    task_b: tuple[str, ...] = param(TASK_B_SKILLS, "Task-B (interaction) skills.")
    kinds: tuple[str, ...] = param(
        KINDS[:3],
        "Residuals to train (the *_nofinger pair serves the −Finger row; it trains with the "
        "stabilizer's and task_b_ppo's settings).",
        choices=KINDS,
    )
    env: EnvParams = param(EnvParams(), "The residual environments.")
    stabilizer: StabilizerPPO = param(StabilizerPPO(), "PPO of the Task-A stabilizers.")
    task_b_ppo: TaskBPPO = param(TaskBPPO(), "PPO of the Task-B residuals.")
    fullres: FullResPPO = param(FullResPPO(), "PPO of the FullRes. residuals.")
    num_shards: int = param(36, "Shards over the residuals (one per residual).", range=(1, 10_000))
    seed: int = param(
        0, "Training seed (item k trains with item_seed(seed, k)).", range=(0, 2**31 - 1)
    )

    def check(self) -> None:
        for key, names, valid in (
            ("task_a", self.task_a, TASK_A_SKILLS),
            ("task_b", self.task_b, TASK_B_SKILLS),
        ):
            for name in names:
                if name not in valid or (key == "task_a" and name not in SKILLS):
                    raise ComposeConfigError(
                        f"compose.{key}: unknown skill {name!r}; valid: {', '.join(valid)}"
                    )
            if len(set(names)) != len(names):
                raise ComposeConfigError(f"compose.{key} repeats a skill: {list(names)}")
        if not self.kinds or len(set(self.kinds)) != len(self.kinds):
            raise ComposeConfigError(
                f"compose.kinds must name each of {', '.join(KINDS)} at most once, got "
                f"{list(self.kinds)}"
            )

    def ppo(self, kind: str) -> PPOParams:
        """The PPO settings of residual ``kind``."""
        table = {"stabilizer": self.stabilizer, "task_b": self.task_b_ppo, "fullres": self.fullres}
        table["stabilizer_nofinger"], table["task_b_nofinger"] = self.stabilizer, self.task_b_ppo
        return table[kind]
