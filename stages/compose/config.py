"""Configuration of the compose stage (residual training; frozen dataclasses validated by field
metadata). The defaults are params.yaml's default profile.

The residual vocabulary (:data:`KINDS`, the skills, :class:`EnvParams`) is shared with the
stabilize stage (:mod:`stages.stabilize`), which trains the ``PER_SKILL`` kinds;
compose trains the ``PAIR_KINDS`` with the stabilize stage's stabilizers alongside. The stabilize
stage's configuration (:class:`StabilizeConfig`, section ``stabilize``) is declared here too
(stages/__init__.py): a config module imports no other stage's code, and the stabilizer's
settings are this vocabulary's (its PPO is :class:`PPOParams`, its environment
:class:`EnvParams`'s stabilizer part)."""

from __future__ import annotations

from dataclasses import dataclass, replace

from pipeline.config import Validated, param
from pipeline.schema import shared
from stages.compose.ppo_params import PPOConfigError, PPOParams
from stages.held.skills import SKILLS

__all__ = [
    "KINDS",
    "NO_FINGER_MASK",
    "PAIR_KINDS",
    "PER_SKILL",
    "STABILIZER_OF",
    "ComposeConfig",
    "ComposeConfigError",
    "StabilizeConfig",
    "StabilizeConfigError",
    "StabilizerEnvParams",
    "StabilizerPPO",
    "EnvParams",
    "FullResPPO",
    "TaskBEnvParams",
    "TaskBPPO",
    "residual_env",
    "TASK_A_SKILLS",
    "TASK_B_SKILLS",
    "TASK_B_VIEWS",
    "check_kinds",
    "check_skills",
]

TASK_A_SKILLS = ("GraspBall", "PickStick", "PickCan", "PourMug")
TASK_B_SKILLS = ("OpenDoor", "PushButton", "OpenMicrowave", "TurnOnSwitch")
KINDS = ("stabilizer", "task_b", "fullres", "stabilizer_nofinger", "task_b_nofinger")
"""DexCompose's residuals: the Task-A stabilizer (one per Task-A skill), the masked Task-B
residual and the unmasked FullRes. residual (one per pair each), and the −Finger row's pair
(no finger allocation: mask 11111, every finger Task A's): its stabilizer on all finger joints
(one per Task-A skill) and its wrist-only Task-B residual (one per pair)."""
PER_SKILL = ("stabilizer", "stabilizer_nofinger")
"""The kinds trained once per Task-A skill, by the stabilize stage (the others: once per pair,
by this stage)."""
PAIR_KINDS = tuple(k for k in KINDS if k not in PER_SKILL)
"""The kinds this stage trains."""
STABILIZER_OF = {"task_b": "stabilizer", "task_b_nofinger": "stabilizer_nofinger"}
"""A Task-B kind -> the stabilizer kind that runs alongside it (FullRes.: none, its
definition)."""
TASK_B_STABILIZER = ("trained", "hold")
TASK_B_VIEWS = ("measured", "commanded")
"""What the frozen Task-B policy reads of the preserved fingers (stages.compose.terms.TaskBView)."""
NO_FINGER_MASK = "11111"


class ComposeConfigError(PPOConfigError):
    """A compose parameter out of range, or an unknown skill or kind."""


def check_skills(section: str, task_a, task_b, error: type[Exception]) -> None:
    """Every skill known and listed once (``<section>.task_a`` / ``.task_b``)."""
    for key, names, valid in (("task_a", task_a, TASK_A_SKILLS), ("task_b", task_b, TASK_B_SKILLS)):
        for name in names:
            if name not in valid or (key == "task_a" and name not in SKILLS):
                raise error(f"{section}.{key}: unknown skill {name!r}; valid: {', '.join(valid)}")
        if len(set(names)) != len(names):
            raise error(f"{section}.{key} repeats a skill: {list(names)}")


def check_kinds(section: str, kinds, valid, error: type[Exception]) -> None:
    """``<section>.kinds`` names each of ``valid`` at most once, and one at least."""
    if not kinds or len(set(kinds)) != len(kinds):
        raise error(
            f"{section}.kinds must name each of {', '.join(valid)} at most once, got {list(kinds)}"
        )


@dataclass(frozen=True)
class TaskBEnvParams(Validated, section="compose.env", error=ComposeConfigError):
    """The Task-B and FullRes. residual environments' settings (the stabilizer's are
    ``stabilize.env``; the transition is the runtime's, one for every side, so it must equal
    ``stabilize.env.transition_steps``)."""

    beta_wrist_translation: float = param(
        0.02, "The Task-B residual's bound on the wrist slides [m].", range=(0.0, 1.0)
    )
    beta_wrist_rotation: float = param(
        0.1, "The Task-B residual's bound on the wrist rotations [rad].", range=(0.0, 2.0)
    )
    beta_fingers: float = param(
        0.2, "The Task-B residual's bound on finger joints [rad].", range=(0.0, 2.0)
    )
    beta_fingers_full: float = param(
        1.0,
        "The FullRes. residual's bound on finger joints [rad] (no masks: on the holding "
        "fingers it must undo the frozen Task-B action to keep the grasp).",
        range=(0.0, 3.5),
    )
    task_b_episode_steps: int = param(
        40, "Control steps per Task-B episode (0: the skill's own time limit).", range=(0, 100_000)
    )
    task_b_view: str = param(
        "measured",
        "What the frozen Task-B policy reads of the preserved fingers in a masked row: "
        "measured, or commanded (its own last targets; stages.compose.terms.TaskBView).",
        choices=TASK_B_VIEWS,
    )
    transition_steps: int = param(
        10, "Scripted transition steps at an episode's start.", range=(0, 100_000)
    )

    def check(self) -> None:
        steps = self.task_b_episode_steps
        if steps and steps <= self.transition_steps:
            raise ComposeConfigError(
                f"compose.env.task_b_episode_steps={steps} must exceed transition_steps="
                f"{self.transition_steps}"
            )


@dataclass(frozen=True)
class TaskBPPO(PPOParams, section="compose.task_b_ppo", error=ComposeConfigError):
    """PPO of a Task-B residual (one per pair)."""


@dataclass(frozen=True)
class FullResPPO(PPOParams, section="compose.fullres", error=ComposeConfigError):
    """PPO of a FullRes. residual (one per pair; every action dimension, no masks)."""


@dataclass(frozen=True)
class ComposeConfig(Validated, section="compose", error=ComposeConfigError):
    """Every parameter of the compose stage.

    Work items, in order: per kind of ``kinds`` in :data:`KINDS` order, one item per pair
    (``task_a`` x ``task_b``, Task A major); with ``num_shards`` = the item count every shard
    trains one residual. A Task-B residual trains with the stabilize stage's stabilizer of its
    Task A alongside (``task_b_stabilizer``).
    """

    task_a: tuple[str, ...] = param(TASK_A_SKILLS, "Task-A (retention) skills.")
    task_b: tuple[str, ...] = param(TASK_B_SKILLS, "Task-B (interaction) skills.")
    kinds: tuple[str, ...] = param(
        ("task_b", "fullres"),
        "Residuals to train (task_b_nofinger serves the −Finger row; it trains with "
        "task_b_ppo's settings; the stabilizers are the stabilize stage's).",
        choices=PAIR_KINDS,
    )
    task_b_stabilizer: str = param(
        "trained",
        "What holds the preserved joints while a Task-B residual trains: the stabilize stage's "
        "trained stabilizer (frozen; the paper's order) or q_hold (no stabilizer: the training "
        "condition before the stabilize stage, for comparing the orders).",
        choices=TASK_B_STABILIZER,
    )
    env: TaskBEnvParams = param(TaskBEnvParams(), "The Task-B and FullRes. environments.")
    task_b_ppo: TaskBPPO = param(TaskBPPO(), "PPO of the Task-B residuals.")
    fullres: FullResPPO = param(FullResPPO(), "PPO of the FullRes. residuals.")
    budget_scale: dict[str, int] = param(
        {},
        "PPO iterations multiplier per Task-B skill, applied to every residual kind of its "
        "pairs alike (Task-B, FullRes., -Finger: every row gets the same budget on a pair); "
        "a skill not listed trains task_b_ppo's / fullres's iterations.",
    )
    num_shards: int = param(32, "Shards over the residuals (one per residual).", range=(1, 10_000))
    seed: int = param(
        0, "Training seed (item k trains with item_seed(seed, k)).", range=(0, 2**31 - 1)
    )

    def check(self) -> None:
        check_skills("compose", self.task_a, self.task_b, ComposeConfigError)
        check_kinds("compose", self.kinds, PAIR_KINDS, ComposeConfigError)
        unknown = sorted(set(self.budget_scale) - set(TASK_B_SKILLS))
        if unknown:
            raise ComposeConfigError(
                f"compose.budget_scale names unknown Task-B skills {unknown}; valid: "
                f"{list(TASK_B_SKILLS)}"
            )
        for name, scale in self.budget_scale.items():
            if not 1 <= scale <= 1000:
                raise ComposeConfigError(
                    f"compose.budget_scale.{name}: {scale} is out of range; valid range: [1, 1000]"
                )

    def ppo(self, kind: str, task_b: str | None = None) -> PPOParams:
        """The PPO settings of residual ``kind`` on a pair with Task B ``task_b`` (its
        ``budget_scale`` times the kind's iterations; None: the kind's own settings)."""
        table = {"task_b": self.task_b_ppo, "fullres": self.fullres}
        table["task_b_nofinger"] = self.task_b_ppo
        base = table[kind]
        scale = self.budget_scale.get(task_b, 1) if task_b is not None else 1
        return base if scale == 1 else replace(base, iterations=base.iterations * scale)


# ---- the stabilize stage's configuration (stages.stabilize; module docstring) --------------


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
class EnvParams(TaskBEnvParams, section="compose.env", error=ComposeConfigError):
    """The residual environments' settings (stages.compose.residual_envs, .task_b_env; the
    bounds are stages.compose.runtime.ResidualBounds), as the environments take them: merged
    from ``stabilize.env`` (the stabilizer's bound and episodes) and ``compose.env`` (the
    Task-B residuals' bounds and episodes) by :func:`residual_env`. Recorded in every
    residual's meta, so an evaluation scales and runs it as trained. Each field is its source
    section's (default, help and range): :class:`TaskBEnvParams`' by inheritance, the
    stabilizer's two from :class:`StabilizerEnvParams`."""

    beta: float = shared(StabilizerEnvParams, "beta")
    stabilizer_episode_steps: int = shared(StabilizerEnvParams, "episode_steps")

    def check(self) -> None:
        super().check()
        if self.stabilizer_episode_steps <= self.transition_steps:
            raise ComposeConfigError(
                f"compose.env.stabilizer_episode_steps={self.stabilizer_episode_steps} must "
                f"exceed transition_steps={self.transition_steps}"
            )


def residual_env(
    beta: float,
    stabilizer_episode_steps: int,
    transition_steps: int,
    task_b: TaskBEnvParams | None = None,
) -> EnvParams:
    """The environments' settings from the stabilizer's (``stabilize.env``) and, for the
    Task-B residuals, ``compose.env`` (None: a stabilizer's environment, no Task B)."""
    if task_b is not None and task_b.transition_steps != transition_steps:
        raise ComposeConfigError(
            f"compose.env.transition_steps={task_b.transition_steps} differs from "
            f"stabilize.env.transition_steps={transition_steps}: the runtime runs one transition "
            "for both sides, and the stabilizer runs alongside as trained; set them equal"
        )
    b = task_b or TaskBEnvParams(task_b_episode_steps=0, transition_steps=transition_steps)
    return EnvParams(
        beta=beta,
        beta_wrist_translation=b.beta_wrist_translation,
        beta_wrist_rotation=b.beta_wrist_rotation,
        beta_fingers=b.beta_fingers,
        beta_fingers_full=b.beta_fingers_full,
        stabilizer_episode_steps=stabilizer_episode_steps,
        task_b_episode_steps=b.task_b_episode_steps,
        task_b_view=b.task_b_view,
        transition_steps=transition_steps,
    )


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
