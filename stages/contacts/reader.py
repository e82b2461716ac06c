"""The contacts artifact as other stages read it (the contacts stage's public reader).

A contacts shard holds ``contacts.parquet`` (one row per accepted configuration: ``config_id``,
``object_id``, ``mode``, ``hand_q``, ``object_pose``, ``in_contact``, ``contact_normal_obj``,
...; layout in :mod:`stages.contacts.table`) and ``meta.json`` (:func:`read_meta`: the hand,
its fingers in pad order, the scene). Other stages import nothing
else of ``stages.contacts``; the scene the configurations were found in is rebuilt from the
contacts config with :func:`stages.sim.scene_config.scene_from_config`.
"""

from __future__ import annotations

from stages.contacts.config import GRASP_MODES
from stages.contacts.table import ContactsTableError, read_contacts, read_meta, to_numpy

__all__ = ["GRASP_MODES", "ContactsTableError", "read_contacts", "read_meta", "to_numpy"]
