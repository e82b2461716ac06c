"""The contacts stage: fingertip-pad contact configurations on every object, by IK.

Modules: ``config`` (ContactsConfig, scene_from_config), ``surface`` (nearest points on the
collision hulls), ``hand`` (wrist conversions, IK problems), ``sampling`` (targets),
``grasp`` and ``faces`` (grasp sites, fitted hand, finger closure), ``solve``
(batched / mink IK), ``repair`` (penetration penalties), ``acceptance`` (MuJoCo checks),
``chunk`` (one work item), ``table`` (Parquet layout, reader) and ``stage`` (the registered
stage). Importing the package imports nothing heavy; import ``stages.contacts.stage`` to register.
"""

__all__: list[str] = []
