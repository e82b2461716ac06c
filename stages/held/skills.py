"""The Task-A skills of DexCompose: which object each holds, how high it lifts, how it tilts."""

from __future__ import annotations

from typing import NamedTuple

__all__ = ["SKILLS", "Skill", "SkillError", "get_skill"]


class SkillError(ValueError):
    """An unknown skill name."""


class Skill(NamedTuple):
    """One Task-A (retention) skill.

    Attributes:
        name: skill name ("GraspBall", ...).
        object_id: the object it holds (a decompose object id).
        lift_height: wrist lift after the grasp [m].
        tilt: wrist rotation about the world x axis after the lift [rad] (pouring pose).
        description: one sentence for people and language models.
        seed_shape: the shape IK seed grasps assume (:data:`stages.held_states.seed_grasps.SHAPES`).
        seed_layout: the IK seed pad layout (:data:`stages.held_states.seed_grasps.LAYOUTS`);
            empty: the shape's default.
        squeeze: the skill's finger squeeze past the grasp [rad], overriding
            ``phases.squeeze`` (a heavier object needs more normal force); None: the phases'.
    """

    name: str
    object_id: str
    lift_height: float
    tilt: float
    description: str
    seed_shape: str
    seed_layout: str = ""
    squeeze: float | None = None


SKILLS: dict[str, Skill] = {
    s.name: s
    for s in (
        Skill(
            "GraspBall",
            "ball",
            0.10,
            0.0,
            "grasp a ball and hold it lifted off the table",
            "sphere",
        ),
        Skill(
            "PickStick",
            "stick",
            0.10,
            0.0,
            "pick up a thin stick (marker) and hold it",
            "lying_cylinder",
            seed_layout="stick_pinch",
            squeeze=0.1,
        ),
        Skill(
            "PickCan",
            "can_small",
            0.10,
            0.0,
            "pick up a soup can and hold it upright",
            "cylinder",
            seed_layout="can",
            squeeze=0.5,
        ),
        Skill(
            "PourMug", "mug", 0.10, 1.0, "pick up a mug and tilt it into a pouring pose", "cylinder"
        ),
    )
}
"""The four Task-A skills with their default objects (procedural catalog ids)."""


def get_skill(name: str, object_override: str | None = None) -> Skill:
    """Look a skill up by name.

    Args:
        name: skill name.
        object_override: another object id to hold (e.g. can_large or a YCB id), or None.

    Raises:
        SkillError: for an unknown name (lists the valid ones).
    """
    if name not in SKILLS:
        raise SkillError(f"unknown Task-A skill {name!r}; valid skills: {sorted(SKILLS)}")
    skill = SKILLS[name]
    return skill._replace(object_id=object_override) if object_override else skill
