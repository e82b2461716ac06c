"""The scene a held state lives in: the contacts stage's scene of one object, rebuilt (and
cached per process) exactly as the contacts stage built it, so grasps, held states and release
trials belong to the same model; its model parts and fingerprint
(:func:`stages.held.states.model_parts`)."""

from __future__ import annotations

import functools
import json
from pathlib import Path

from stages.held.fingers import FingerMap
from stages.held.states import fingerprint_of_parts, model_parts
from stages.sim.scene import Scene
from stages.sim.scene_config import scene_from_config

__all__ = ["fresh_scene", "scene_parts", "scene_tools", "skill_scene"]


@functools.lru_cache(maxsize=16)
def skill_scene(scene_cfg, object_xml: str) -> Scene:
    """The contacts stage's scene for one object (cached per process).

    Args:
        scene_cfg: a :class:`stages.contacts.config.SceneConfig` (hashable, frozen).
        object_xml: the object's object.xml.
    """
    return scene_from_config(scene_cfg, Path(object_xml))


def fresh_scene(scene_cfg, object_xml: str) -> Scene:
    """A newly built (uncached) scene; used by the exact-restore and re-check paths."""
    return skill_scene.__wrapped__(scene_cfg, object_xml)


@functools.lru_cache(maxsize=16)
def scene_parts(scene_cfg, object_xml: str) -> str:
    """JSON of a skill scene's :func:`~stages.held.states.model_parts` (cached)."""
    return json.dumps(model_parts(skill_scene(scene_cfg, object_xml).model), sort_keys=True)


@functools.lru_cache(maxsize=16)
def scene_tools(scene_cfg, object_xml: str) -> tuple[Scene, FingerMap, str]:
    """The skill scene of one object, its finger map and its model fingerprint (cached)."""
    scene = skill_scene(scene_cfg, object_xml)
    parts = json.loads(scene_parts(scene_cfg, object_xml))
    return scene, FingerMap(scene), fingerprint_of_parts(parts)
