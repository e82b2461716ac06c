"""Task-A primitive skills (issue 27): GraspBall, PickStick, PickCan, PourMug.

Each skill's environment is a :class:`~stages.primitives.task_a_env.TaskAEnv` on the skill's
object (:data:`stages.held.skills.SKILLS`); its expert is the scripted
:class:`~stages.primitives.task_a_expert.TaskAExpert`. A factory takes the contacts scene
config and the settings of :class:`TaskAEnv` (``object_dir``, the decompose directory of the
skill's object, and ``references``, the reference actions of its held states, are required).
"""

from __future__ import annotations

import functools

from stages.held.skills import SKILLS, get_skill
from stages.primitives.skill import SkillError
from stages.primitives.task_a_env import TaskAEnv
from stages.primitives.task_a_expert import TaskAExpert

__all__ = ["ENVS", "EXPERTS", "make_env"]


def make_env(name: str, scene_cfg, **settings) -> TaskAEnv:
    """The environment of Task-A skill ``name``; ``settings``: :class:`TaskAEnv`'s keywords,
    ``object_dir`` and ``references`` required, ``object_id`` optional (another object)."""
    missing = [k for k in ("object_dir", "references") if k not in settings]
    if missing:
        raise SkillError(
            f"{name}: settings need {missing} (the decompose directory of its object, the "
            "reference actions of its held states)"
        )
    object_id = settings.pop("object_id", None)
    return TaskAEnv(scene_cfg, get_skill(name, object_id), **settings)


ENVS: dict = {name: functools.partial(make_env, name) for name in SKILLS}
"""Skill name -> environment factory."""

EXPERTS: dict = {name: TaskAExpert for name in SKILLS}
"""Skill name -> scripted expert class."""
