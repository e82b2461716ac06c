"""Configuration of the primitives stage (frozen dataclasses validated by field metadata)."""

from __future__ import annotations

from dataclasses import dataclass

from pipeline.config import Validated, param
from stages.primitives.registry import TASK_A, skill_names

__all__ = [
    "DaggerParams",
    "DartParams",
    "PolicyParams",
    "PrimitivesConfig",
    "PrimitivesConfigError",
    "SkillEnvParams",
]


class PrimitivesConfigError(ValueError):
    """A primitives parameter out of range or an unknown skill."""


@dataclass(frozen=True)
class SkillEnvParams(Validated, section="primitives.env", error=PrimitivesConfigError):
    """Episode randomization and timing of the Task-A environments."""

    control_dt: float = param(0.02, "Seconds per action.", range=(0.002, 1.0))
    max_steps: int = param(150, "Control steps before an episode times out.", range=(1, 100_000))
    hold_steps: int = param(
        10, "Control steps success must last for an episode to count.", range=(1, 10_000)
    )
    object_range: tuple[float, float] = param(
        (0.04, 0.04), "Half-widths of the object's uniform x, y offset on the table [m]."
    )
    start_range: tuple[float, float, float] = param(
        (0.02, 0.02, 0.01), "Half-widths of the hand's start offset (x, y, z) [m]."
    )


@dataclass(frozen=True)
class DartParams(Validated, section="primitives.dart", error=PrimitivesConfigError):
    """DART noise of the demonstrations (executed = expert + AR(1) noise; label = expert)."""

    wrist_pos: float = param(0.001, "Noise std of the wrist translation [m].", range=(0.0, 0.1))
    wrist_rot: float = param(0.0075, "Noise std of the wrist rotation [rad].", range=(0.0, 1.0))
    joints: float = param(0.0125, "Noise std of the finger joint targets [rad].", range=(0, 1))
    rho: float = param(0.9, "Step-to-step correlation of the noise.", range=(0.0, 0.999))


@dataclass(frozen=True)
class PolicyParams(Validated, section="primitives.policy", error=PrimitivesConfigError):
    """The base policy's network and its training (stages.primitives.policy)."""

    history: int = param(2, "Observations the policy reads (the seed: 2).", range=(1, 16))
    horizon: int = param(8, "Actions per predicted chunk.", range=(1, 64))
    width: int = param(256, "Hidden width of the velocity MLP.", range=(8, 4096))
    depth: int = param(3, "Hidden layers.", range=(1, 16))
    sampler_steps: int = param(4, "Euler steps of the flow ODE per chunk.", range=(1, 100))
    execute: int = param(
        2, "Actions of every chunk executed before the policy replans (<= horizon).", range=(1, 64)
    )
    ensemble: bool = param(
        True,
        "Temporal ensembling: execute the mean of every stored chunk's action for the step "
        "(a prediction every `execute` steps) instead of one chunk's actions in turn.",
    )
    ensemble_decay: float = param(
        0.0,
        "Ensemble weight exp(-decay * age) of a chunk predicted `age` steps ago (0: uniform).",
        range=(0.0, 10.0),
    )
    steps: int = param(3000, "Optimizer steps.", range=(1, 10_000_000))
    batch_size: int = param(128, "Samples per step.", range=(1, 65_536))
    lr: float = param(0.001, "Peak learning rate (cosine schedule).", range=(1e-7, 1.0))


@dataclass(frozen=True)
class DaggerParams(Validated, section="primitives.dagger", error=PrimitivesConfigError):
    """DAgger rounds after behaviour cloning: the policy drives, the expert labels the states
    it visits, and the policy goes on training on the demonstrations and every round's
    episodes together."""

    rounds: int = param(0, "DAgger rounds (0: behaviour cloning only).", range=(0, 100))
    episodes: int = param(32, "Policy rollouts per round (stream DAGGER).", range=(1, 100_000))
    steps: int = param(1000, "Optimizer steps per round.", range=(1, 10_000_000))
    lr: float = param(0.0003, "Peak learning rate of a round (cosine).", range=(1e-7, 1.0))


@dataclass(frozen=True)
class LockParams(Validated, section="primitives.lock", error=PrimitivesConfigError):
    """Task-B episodes with fingers locked curled (stages.primitives.locking): a share of the
    listed skills' demonstrations, and as many extra evaluation episodes as ``eval_episodes``
    (controllers ``expert_locked``, ``policy_locked``), all of them locked."""

    skills: tuple[str, ...] = param(
        ("OpenMicrowave",),
        "Task-B skills whose demonstrations include locked fingers (those of primitives.skills "
        "that are built).",
    )
    fraction: float = param(
        0.75, "Share of those skills' demonstrations with fingers locked.", range=(0.0, 1.0)
    )
    curl: float = param(
        0.8,
        "How far toward its upper limit a locked joint's target may be drawn (0: open).",
        range=(0.01, 1.0),
    )


@dataclass(frozen=True)
class PrimitivesConfig(Validated, section="primitives", error=PrimitivesConfigError):
    """Every parameter of the primitives stage; the defaults are params.yaml's default profile.

    The scene (hand, table, simulation options) is the contacts stage's, the objects the
    decompose stage's (the Task-A skills' catalog objects).
    """

    skills: tuple[str, ...] = param(
        skill_names(),
        "Skills to build, Task A then Task B (registered ones: stages.primitives.registry).",
    )
    demos: int = param(256, "Expert demonstrations per skill.", range=(1, 1_000_000))
    eval_episodes: int = param(
        32,
        "Randomized evaluation episodes per skill, for the expert and the policy.",
        range=(1, 1_000_000),
    )
    mcap_samples: int = param(
        1,
        "Expert and policy evaluation rollouts per skill also written as MCAP.",
        range=(0, 1000),
    )
    env: SkillEnvParams = param(SkillEnvParams(), "Environment settings.")
    dart: DartParams = param(DartParams(), "Demonstration noise.")
    policy: PolicyParams = param(PolicyParams(), "Base policy.")
    dagger: DaggerParams = param(DaggerParams(), "DAgger rounds after behaviour cloning.")
    lock: LockParams = param(LockParams(), "Demonstrations with fingers locked curled.")
    demo_tail: int = param(
        0,
        "Control steps a demonstration goes on past the held success that ends an evaluation "
        "episode (the expert keeps holding; capped at the episode's max_steps): the policy "
        "learns to stay put after its own success, which may come later than the expert's.",
        range=(0, 100_000),
    )
    threads: int = param(1, "Torch threads per skill (results depend on it).", range=(1, 256))
    num_shards: int = param(8, "Shards over the skills (one per skill).", range=(1, 10_000))
    seed: int = param(0, "Seed of the evaluation episodes (stream EVAL).", range=(0, 2**31 - 1))
    train_seed: int = param(
        -1,
        "Training seed: the demonstrations' episodes and noise (streams DEMO, NOISE), the "
        "network's initialization and the training batches; -1: the same as seed. The "
        "evaluation episodes stay those of seed, on their own stream (never a demonstration's).",
        range=(-1, 2**31 - 1),
    )

    @property
    def training_seed(self) -> int:
        """The seed of demonstrations and training (``train_seed``, or ``seed`` if -1)."""
        return self.seed if self.train_seed < 0 else self.train_seed

    def check(self) -> None:
        if self.policy.execute > self.policy.horizon:
            raise PrimitivesConfigError(
                f"primitives.policy.execute ({self.policy.execute}) must be <= "
                f"primitives.policy.horizon ({self.policy.horizon})"
            )
        known = skill_names()
        for name in self.skills:
            if name not in known:
                raise PrimitivesConfigError(
                    f"primitives.skills: unknown skill {name!r}; registered skills: "
                    f"{', '.join(known)}"
                )
        task_b = [s for s in known if s not in TASK_A]
        for name in self.lock.skills:
            if name not in task_b:
                raise PrimitivesConfigError(
                    f"primitives.lock.skills: {name!r} is not a Task-B skill; valid: "
                    f"{', '.join(task_b)}"
                )
        if not self.skills:
            raise PrimitivesConfigError(f"primitives.skills must name one of {', '.join(known)}")
        if len(set(self.skills)) != len(self.skills):
            raise PrimitivesConfigError(f"primitives.skills repeats a skill: {list(self.skills)}")
        kinds = {name in TASK_A for name in self.skills}
        if len(kinds) > 1 and self.num_shards != len(self.skills):
            raise PrimitivesConfigError(
                f"primitives.num_shards={self.num_shards} with Task-A and Task-B skills: a "
                "shard's demonstrations share one observation width (Task A 37, Task B 33), so "
                f"use num_shards = len(skills) = {len(self.skills)}"
            )
