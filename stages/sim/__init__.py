"""Simulation domain code shared by the stages.

Modules: ``hand_spec`` (validated hand descriptions), ``scene`` (tabletop scene builder),
``wrist_mount`` (6-DoF wrist for wrist-less hands), ``tactile`` (fingertip marker fields),
``hand_mirror`` (left-hand generator) and the MCAP episode writer. Import the module you need;
this package imports nothing so that light users do not pay for MuJoCo or MCAP.
"""

__all__: list[str] = []
