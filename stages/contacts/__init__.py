"""The contacts stage: fingertip-pad contact configurations on every object, by IK.

Modules: ``config`` (ContactsConfig), ``sample`` (one sampled contact problem), ``sampling``
(push targets), ``grasp_sampler``, ``grasp`` and ``faces`` (grasp sites, fitted hand, finger
closure), ``draw`` (one sample of any mode), ``solve`` (batched / mink IK), ``repair``
(penetration penalties), ``acceptance`` (MuJoCo checks), ``chunk`` (one work item), ``table``
(Parquet layout), ``reader`` (what other stages read) and ``stage`` (the registered stage).
Surfaces, grasp-site geometry, wrist conversions and IK problems are shared code
(:mod:`stages.sim.surface`, :mod:`stages.sim.grasp_sites`, :mod:`stages.ik.hand`); the scene
is rebuilt with :func:`stages.sim.scene_config.scene_from_config`. Importing the package
imports nothing heavy; import ``stages.contacts.stage`` to register.
"""

__all__: list[str] = []
