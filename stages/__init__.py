"""dexforge's stages: one module (or small package) per stage of the pipeline graph.

Importing this package declares every stage to :mod:`pipeline.registry` (each registers when
first looked up). Shared domain code lives in subpackages that register nothing:
``stages.sim`` (hand spec, scene builder, tactile pads, MCAP episodes), ``stages.ik`` (IK
solvers), ``stages.policies`` (networks),
``stages.datasets`` (the episode format), ``stages.relocation`` (the tabletop relocation task:
harness, scripted controller, planar geometry, placement and pinch fits) and ``stages.held``
(held states: skills, scenes, fingerprints, exact restore, recording); each is part of the
code version of every stage whose package imports it (transitively).
"""

from pipeline.registry import declare_shared_code, declare_stages

SHARED_CODE = (
    "stages/sim",
    "stages/ik",
    "stages/datasets",
    "stages/policies",
    "stages/relocation",
    "stages/held",
)
declare_shared_code(*SHARED_CODE)

STAGE_MODULES = (
    "decompose.stage",
    "contacts.stage",
    "synthesize.stage",
    "held_states.stage",
    "release.stage",
    "train.stage",
    "primitives.stage",
    "held_policy.stage",
    "evaluate.stage",
    "compose.stage",
    "composite.stage",
)
"""The module of every stage (its package is the stage's name); each is imported when its
stage is first looked up (:func:`pipeline.registry.get_stage`), so a stage's run imports only
its own and its upstreams' code."""

declare_stages({m.split(".")[0]: f"stages.{m}" for m in STAGE_MODULES})
