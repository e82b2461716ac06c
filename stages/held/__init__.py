"""Held states, shared by the held_states and release stages (DexCompose): domain code that
imports no stage.

Modules: ``skills`` (the Task-A skills: object, lift, tilt), ``scene`` (the contacts stage's
scene of one object rebuilt and cached, its fingerprint), ``fingers`` (finger map, per-finger
normal forces, object pose), ``states`` (state vectors, model fingerprints, exact restore,
library files) and ``recording`` (MCAP samples of disturbance tests and release trials).
"""

__all__: list[str] = []
