"""The tabletop relocation task, shared by the stages that simulate it.

Domain code (like :mod:`stages.sim`), imported by synthesize, train and evaluate, never
importing a stage itself:

- :mod:`~stages.relocation.contact`: push-mode contact configurations, planar yaw, push directions;
- :mod:`~stages.relocation.geometry`: planar frames and scene turns of training samples;
- :mod:`~stages.relocation.task`: tasks, their parameters, goal sampling, the success criterion;
- :mod:`~stages.relocation.harness`: the live simulation and closed-loop rollouts;
- :mod:`~stages.relocation.carry`: the caging pinch (a grasp-mode configuration squeezed and
  carried in the plane while the object slides on the table);
- :mod:`~stages.relocation.scripted`: the privileged scripted controller (the reference row of
  the evaluation and the expert of train's closed-loop demonstrations): the pinch where the
  object has a grasp configuration, else a push;
- :mod:`~stages.relocation.placement` and :mod:`~stages.relocation.pinch`: the contact-building
  policy's placement post-processing (pads projected onto the object; pinch refits), used by
  train's demonstrations and by evaluate.
"""
