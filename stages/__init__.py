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

STAGES = {
    "decompose": ("decompose.stage", "decompose.config:DecomposeConfig"),
    "contacts": ("contacts.stage", "contacts.config:ContactsConfig"),
    "synthesize": ("synthesize.stage", "synthesize.config:SynthesizeConfig"),
    "held_states": ("held_states.stage", "held_states.config:HeldStatesConfig"),
    "release": ("release.stage", "release.config:ReleaseConfig"),
    "train": ("train.stage", "train.config:TrainStageConfig"),
    "primitives": ("primitives.stage", "primitives.config:PrimitivesConfig"),
    "held_policy": ("held_policy.stage", "held_policy.config:HeldPolicyConfig"),
    "evaluate": ("evaluate.stage", "evaluate.config:EvaluateConfig"),
    "compose": ("compose.stage", "compose.config:ComposeConfig"),
    "composite": ("composite.stage", "composite.config:CompositeConfig"),
}
"""Every stage: the module that registers it and where its config class lives (both under
``stages.<name>``). The stage module is imported when the stage is first looked up
(:func:`pipeline.registry.get_stage`), so a stage's run imports only its own and its
upstreams' code; validating every section of params.yaml imports only the config modules
(:func:`pipeline.registry.get_config`), which import no heavy library (torch, rsl-rl,
trimesh, CoACD, scipy.stats; tests/pipeline/test_lazy_stages.py checks it). A stage module's
``config`` must be the declared class (the registry refuses a mismatch)."""

STAGE_MODULES = tuple(module for module, _ in STAGES.values())
"""The module of every stage (its package is the stage's name)."""

declare_stages(
    {name: (f"stages.{module}", f"stages.{config}") for name, (module, config) in STAGES.items()}
)
