"""dexforge's stages: one module (or small package) per stage of the pipeline graph.

Importing this package registers every stage with :mod:`pipeline.registry`. Shared domain code
lives in subpackages that register nothing: ``stages.sim`` (hand spec, scene builder, tactile
pads, MCAP episodes), ``stages.ik`` (IK solvers) and ``stages.policies`` (networks).
"""

import importlib

STAGE_MODULES = (
    "decompose.stage",
    "contacts.stage",
    "synthesize.stage",
    "held_states.stage",
    "release.stage",
    "train.stage",
    "evaluate.stage",
)

for _module in STAGE_MODULES:
    importlib.import_module(f"stages.{_module}")
