"""Task-B primitive skills (issue 27): OpenDoor, PushButton, OpenMicrowave, TurnOnSwitch.

Each is a :class:`~stages.primitives.task_b_env.FixtureEnv` on one fixture of
:mod:`stages.primitives.fixtures`, with a privileged scripted expert of
:mod:`stages.primitives.task_b_experts`. Factories take ``(scene_cfg, **settings)``; settings
are ``poses`` (a :class:`~stages.primitives.fixtures.PoseRange` or ``(x, y, yaw)`` ranges),
``control_dt`` [s], ``max_steps`` and ``start_jitter`` [m]; anything else is a :class:`SkillError`.
"""

from __future__ import annotations

from functools import partial

from stages.primitives.skill import SkillError
from stages.primitives.task_b_env import FixtureEnv
from stages.primitives.task_b_experts import ButtonExpert, HookExpert, SwitchExpert

__all__ = ["ENVS", "EXPERTS", "SKILL_FIXTURES"]

SKILL_FIXTURES: dict[str, tuple[str, int]] = {
    "OpenDoor": ("door", 250),
    "PushButton": ("push_button", 150),
    "OpenMicrowave": ("microwave", 300),
    "TurnOnSwitch": ("rocker_switch", 150),
}
"""Skill name -> (fixture name, default max_steps at 50 Hz control)."""

_SETTINGS = ("poses", "control_dt", "max_steps", "start_jitter")


def _make(skill: str, scene_cfg=None, **settings) -> FixtureEnv:
    unknown = sorted(set(settings) - set(_SETTINGS))
    if unknown:
        raise SkillError(f"{skill}: unknown settings {unknown}; valid: {', '.join(_SETTINGS)}")
    fixture, max_steps = SKILL_FIXTURES[skill]
    settings.setdefault("max_steps", max_steps)
    return FixtureEnv(skill, fixture, scene_cfg, **settings)


ENVS: dict = {skill: partial(_make, skill) for skill in SKILL_FIXTURES}
"""Skill name -> environment factory."""

EXPERTS: dict = {
    "OpenDoor": HookExpert,
    "PushButton": ButtonExpert,
    "OpenMicrowave": HookExpert,
    "TurnOnSwitch": SwitchExpert,
}
"""Skill name -> scripted expert class."""
