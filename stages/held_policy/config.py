"""Configuration of the held_policy stage (frozen dataclasses validated by field metadata)."""

from __future__ import annotations

from dataclasses import dataclass

from pipeline.config import Validated, param
from stages.held.skills import SKILLS, SkillError

__all__ = ["HeldPolicyConfig", "HeldPolicyConfigError"]


class HeldPolicyConfigError(ValueError):
    """A held_policy parameter out of range."""


@dataclass(frozen=True)
class HeldPolicyConfig(Validated, section="held_policy", error=HeldPolicyConfigError):
    """Every parameter of the held_policy stage; the defaults are params.yaml's default profile.

    The environment (randomization, control rate, episode length, success test) is the
    primitives artifact's (``primitives.env``), so a policy runs in the world it was trained and
    evaluated in; the disturbance test and the contact threshold are the held_states
    artifact's (``held_states.disturbance``, ``held_states.phases.contact_force``), so both
    libraries are tested alike.
    """

    skills: tuple[str, ...] = param(
        tuple(SKILLS), "Task-A skills whose frozen policy is rolled out (primitives must hold it)."
    )
    attempts: int = param(
        32,
        "Randomized policy rollouts per skill; every successful end state that passes the "
        "disturbance test is stored.",
        range=(1, 1_000_000),
    )
    chunk_size: int = param(8, "Rollouts per work item.", range=(1, 4096))
    recheck: bool = param(
        False,
        "Also re-run each stored state's disturbance test in a freshly built model with a "
        "jittered push (held_states.disturbance.recheck_jitter), recorded, not used to filter "
        "(held_states always does; it doubles the test's cost).",
    )
    num_shards: int = param(1, "Shards the rollout chunks are split into.", range=(1, 10_000))
    seed: int = param(0, "Base seed of the rollouts' start states.", range=(0, 2**31 - 1))

    def check(self) -> None:
        for name in self.skills:
            if name not in SKILLS:
                raise SkillError(f"unknown Task-A skill {name!r}; valid skills: {sorted(SKILLS)}")
        if not self.skills:
            raise HeldPolicyConfigError(f"skills must name at least one of {sorted(SKILLS)}")
        if len(set(self.skills)) != len(self.skills):
            raise HeldPolicyConfigError(f"held_policy.skills repeats a skill: {list(self.skills)}")
