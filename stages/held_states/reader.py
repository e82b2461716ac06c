"""The held_states artifact as other stages read it (the held_states stage's public reader).

A held_states shard holds ``held_states/<skill>.npz`` per Task-A skill (held MuJoCo states with
the model fingerprint, reference joints, object poses, contacts; the format is
:mod:`stages.held.states`) and ``attempts.parquet``. :func:`load_held_states` gathers one
skill's states over the shards; a state is restored into the scene rebuilt by
:func:`stages.held.scene.scene_tools` with :func:`stages.held.states.restore_state`. Other
stages import nothing else of ``stages.held_states``.
"""

from __future__ import annotations

from stages.held_states.library import LIBRARY_DIR, load_held_states

__all__ = ["LIBRARY_DIR", "load_held_states"]
