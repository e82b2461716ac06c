"""All primitive skills by name: Task A from :mod:`stages.primitives.task_a`, Task B from
:mod:`stages.primitives.task_b`. Each of those modules exposes ``ENVS``, a mapping from skill
name to a factory ``(scene_cfg, **settings) -> SkillEnv`` and ``EXPERTS``, a mapping from skill
name to an :class:`~stages.primitives.skill.Expert` class."""

from __future__ import annotations

from stages.primitives import task_a, task_b
from stages.primitives.skill import SkillError

__all__ = ["TASK_A", "TASK_B", "env_factory", "expert_class", "skill_names"]

TASK_A: tuple[str, ...] = tuple(task_a.ENVS)
TASK_B: tuple[str, ...] = tuple(task_b.ENVS)


def skill_names() -> tuple[str, ...]:
    """Every skill, Task A first."""
    return TASK_A + TASK_B


def _lookup(name: str, table_a: dict, table_b: dict):
    for table in (table_a, table_b):
        if name in table:
            return table[name]
    raise SkillError(f"unknown skill {name!r}; valid: {', '.join(skill_names())}")


def env_factory(name: str):
    """The environment factory of skill ``name``."""
    return _lookup(name, task_a.ENVS, task_b.ENVS)


def expert_class(name: str):
    """The scripted expert class of skill ``name``."""
    return _lookup(name, task_a.EXPERTS, task_b.EXPERTS)
