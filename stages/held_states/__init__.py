"""The held_states stage (DexCompose): held-state libraries of the Task-A skills.

Modules: ``skills`` (skill -> object, lift, tilt), ``config``, ``simulate`` (close, squeeze,
lift, hold; the disturbance test), ``states`` (state vectors, model fingerprints, exact
restore, library files), ``library`` (reading grasps, scenes and libraries), ``seed_grasps``
(IK grasp seeds: ``grasp_source: ik_seed``), ``recording`` (MCAP samples of disturbance
tests and release trials) and
``stage`` (the registered stage).
"""

__all__: list[str] = []
