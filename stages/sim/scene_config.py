"""The contacts stage's scene rebuilt from its config, for every stage that simulates it.

Held states, pushes, demonstrations and evaluation rollouts must run on the model the contact
configurations were found in; each stage rebuilds it from the ``hand``, ``table`` and ``sim``
parts of the contacts config (:attr:`stages.contacts.config.ContactsConfig.scene`) with
:func:`scene_from_config`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Protocol

from stages.sim.hand_spec import load_hand_spec
from stages.sim.scene import Scene, build_scene

__all__ = ["SceneSettings", "scene_from_config"]


class SceneSettings(Protocol):
    """What a scene is rebuilt from: a hand name (or hand.yaml path) and the table and
    simulation sections, each with a ``params()`` giving :class:`~stages.sim.scene.TableParams`
    or :class:`~stages.sim.scene.SimParams` (the contacts config or its ``scene`` part)."""

    @property
    def hand(self) -> str: ...

    @property
    def table(self) -> Any: ...

    @property
    def sim(self) -> Any: ...


def scene_from_config(cfg: SceneSettings, object_xml: Path | None) -> Scene:
    """Build the contacts stage's scene (object at rest at the table centre, no goal marker).

    Args:
        cfg: the contacts config (or its :attr:`~stages.contacts.config.ContactsConfig.scene`).
        object_xml: object.xml of a decompose artifact, or None for the empty table.
    """
    return build_scene(
        load_hand_spec(cfg.hand), object_xml, cfg.table.params(), cfg.sim.params(), goal=False
    )
