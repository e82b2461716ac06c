"""Configuration of the release stage (frozen dataclasses validated by field metadata)."""

from __future__ import annotations

from dataclasses import dataclass

from pipeline.config import Validated, param
from stages.held.skills import SKILLS, SkillError

__all__ = [
    "TASK_B",
    "ReleaseConfig",
    "ReleaseConfigError",
    "SelectorConfig",
    "TrialParams",
]

TASK_B = {
    "OpenDoor": (
        "hook the horizontal bar pull of a cabinet door (20 cm above the table) from above with "
        "the index, middle and ring fingers curled into a hook, the little finger curled away, "
        "and swing the door open toward the hand"
    ),
    "PushButton": (
        "press a small button from above with the index fingertip, the other fingers curled"
    ),
    "OpenMicrowave": (
        "hook the horizontal bar pull of a latched microwave door (20 cm above the table, 6 cm "
        "below the microwave's top) from above with the index, middle and ring fingers curled "
        "into a hook, the little finger curled away, and pull it open past the latch"
    ),
    "TurnOnSwitch": (
        "press the lower end of a wall toggle switch from above with the index fingertip, the "
        "other fingers curled"
    ),
}
"""The Task-B (downstream) skills and a description of each: what the frozen primitive does
(its scripted expert, stages/primitives/task_b_experts.py, and the fixture), so that a mask
chooser reading the prompt knows which fingers Task B moves and where (the seed's AgentSelect
is given Task B's action)."""

_DEFAULT_NEEDS = {
    "OpenDoor": ("ff", "mf", "rf"),  # HookExpert's hook fingers
    "PushButton": ("ff",),  # PressExpert's pointing finger
    "OpenMicrowave": ("ff", "mf", "rf"),
    "TurnOnSwitch": ("ff",),
}


class ReleaseConfigError(ValueError):
    """A release parameter out of range or naming an unknown task."""


@dataclass(frozen=True)
class TrialParams(Validated, section="release.trial", error=ReleaseConfigError):
    """One release trial: restore, open the released fingers over a horizon, disturb, judge."""

    horizon_seconds: float = param(
        0.5, "H: released fingers open toward the open pose over this time [s].", range=(0.01, 10)
    )
    settle_seconds: float = param(
        0.3, "Time after the horizon before judging (a lost object falls) [s].", range=(0, 10)
    )
    disturbance_scale: float = param(
        0.3, "Random push on the object: up to this many times its weight.", range=(0.0, 10.0)
    )
    disturbance_interval: float = param(
        0.1, "A new random push direction and size every this long [s].", range=(0.002, 10.0)
    )
    retain_translation: float = param(
        0.05,
        "Retained: object ends within this distance of its held position [m].",
        range=(0.001, 1.0),
    )
    clean_force: float = param(
        0.2,
        "Clean release: every released finger's normal force stays below this [N].",
        range=(0.0, 100.0),
    )

    clean_displacement: float = param(
        0.01,
        "Clean release: the object also ends within this distance of its held position [m].",
        range=(0.0, 1.0),
    )
    clean_window: float = param(
        0.25,
        "Clean release is judged over this last fraction of the horizon (and the settle).",
        range=(0.0, 1.0),
    )


@dataclass(frozen=True)
class SelectorConfig(Validated, section="release.selector", error=ReleaseConfigError):
    """Mask selection per (Task A, Task B) pair."""

    kind: str = param(
        "external",
        "Selector: heuristic (the seed's baseline), task_aware or external (a chooser's file, "
        "the seed's AgentSelect).",
        choices=("heuristic", "task_aware", "external"),
    )
    min_released: int = param(
        2, "Every selector releases at least this many fingers.", range=(0, 5)
    )
    min_retention: float = param(
        0.8,
        "task_aware: masks below this retention are only used if none reaches it.",
        range=(0.0, 1.0),
    )
    w_retention: float = param(1.0, "task_aware weight of the retention rate.", range=(0, 100))
    w_clean: float = param(0.5, "task_aware weight of the clean-release rate.", range=(0, 100))
    w_needs: float = param(
        1.0, "task_aware weight of the fraction of Task B's fingers released.", range=(0, 100)
    )
    w_dexterity: float = param(
        0.2, "task_aware weight of the fraction of all fingers released.", range=(0, 100)
    )
    task_b_needs: dict[str, tuple[str, ...]] = param(
        dict(_DEFAULT_NEEDS), "Fingers each Task B needs released (finger names)."
    )
    choices_file: str = param(
        "assets/mask_choices/llm.json",
        'external: JSON file {"<TaskA>/<TaskB>": "<mask digits>"}; a relative path is relative '
        "to the repository root (not the working directory). Under assets/ its content is in "
        "the stage's code version (an edit recomputes release); elsewhere rerun with --force.",
    )

    def check(self) -> None:
        unknown = sorted(set(self.task_b_needs) - set(TASK_B))
        if unknown:
            raise ReleaseConfigError(
                f"task_b_needs names unknown Task B {unknown}; valid: {sorted(TASK_B)}"
            )


@dataclass(frozen=True)
class ReleaseConfig(Validated, section="release", error=ReleaseConfigError):
    """Every parameter of the release stage; the defaults are params.yaml's default profile."""

    skills: tuple[str, ...] = param(tuple(SKILLS), "Task-A skills to test (need held states).")
    held_source: str = param(
        "policy",
        "The held-state library the trials start from: ik (the held_states stage's scripted IK "
        "seed grasps) or policy (the held_policy stage's end states of the frozen Task-A "
        "policies).",
        choices=("ik", "policy"),
    )
    task_b: tuple[str, ...] = param(tuple(TASK_B), "Task-B skills to pair with.")
    trials_per_mask: int = param(4, "N: release trials per skill and mask.", range=(1, 100_000))
    chunk_size: int = param(32, "Trials per work item (does not change results).", range=(1, 4096))
    trial: TrialParams = param(TrialParams(), "Release trials.")
    selector: SelectorConfig = param(SelectorConfig(), "Mask selection.")
    mcap_samples: int = param(
        1,
        "Release trials per shard (its first ones) also written as MCAP under mcap/.",
        range=(0, 10_000),
    )
    num_shards: int = param(1, "Shards the trial chunks are split into.", range=(1, 10_000))
    seed: int = param(
        0, "Base seed; trial seeds come from (seed, global trial index).", range=(0, 2**31 - 1)
    )

    def check(self) -> None:
        for name in self.skills:
            if name not in SKILLS:
                raise SkillError(f"unknown Task-A skill {name!r}; valid skills: {sorted(SKILLS)}")
        for name in self.task_b:
            if name not in TASK_B:
                raise ReleaseConfigError(f"unknown Task B {name!r}; valid: {sorted(TASK_B)}")
