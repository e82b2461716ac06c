"""MCAP episode logs for Foxglove: one package for the writer and its parts.

- :mod:`~stages.sim.mcap.writer`: :class:`EpisodeWriter`, one simulated episode of any MuJoCo
  model to one MCAP file (``/tf``, static scene, ``/contacts``, JSON plot channels, metadata);
- :mod:`~stages.sim.mcap.episode`: :func:`write_episode_mcap`, a stored hand-object episode (the
  synthesize feature layout) replayed through the writer;
- :mod:`~stages.sim.mcap.scene`: MuJoCo geoms as Foxglove primitives;
- :mod:`~stages.sim.mcap.contacts`: contacts as points and force arrows;
- :mod:`~stages.sim.mcap.json_channels`: JSON channels with inferred JSON Schemas;
- :mod:`~stages.sim.mcap.tf`: the vectorized ``foxglove.FrameTransforms`` encoder.

Import from the modules (nothing is re-exported here), so a stage's code version covers only
the modules it uses. Reading files back is the tests' job (``tests/stages/sim/mcap/checks.py``:
the ``mcap`` reader, ``protobuf`` decoding and ``pymcap-cli``'s doctor).
"""
