"""The held_states stage (DexCompose): held-state libraries of the Task-A skills.

Modules: ``config``, ``simulate`` (close, squeeze, lift, hold; the disturbance test),
``library`` (reading grasps and libraries), ``seed_grasps`` (IK grasp seeds:
``grasp_source: ik_seed``), ``reader`` (what release reads) and ``stage`` (the registered
stage). Skills, scenes, finger maps, state vectors and MCAP recording are shared with release
in :mod:`stages.held`.
"""

__all__: list[str] = []
