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
    "decompose": ("decompose.stage", "decompose.config:DecomposeConfig", ()),
    "contacts": ("contacts.stage", "contacts.config:ContactsConfig", ("decompose",)),
    "synthesize": (
        "synthesize.stage",
        "synthesize.config:SynthesizeConfig",
        ("decompose", "contacts"),
    ),
    "held_states": (
        "held_states.stage",
        "held_states.config:HeldStatesConfig",
        ("decompose", "contacts"),
    ),
    "release": (
        "release.stage",
        "release.config:ReleaseConfig",
        ("decompose", "contacts", "held_states", "held_policy"),
    ),
    "train": (
        "train.stage",
        "train.config:TrainStageConfig",
        ("decompose", "contacts", "synthesize"),
    ),
    "primitives": (
        "primitives.stage",
        "primitives.config:PrimitivesConfig",
        ("decompose", "contacts", "held_states"),
    ),
    "held_policy": (
        "held_policy.stage",
        "held_policy.config:HeldPolicyConfig",
        ("decompose", "contacts", "held_states", "primitives"),
    ),
    "evaluate": (
        "evaluate.stage",
        "evaluate.config:EvaluateConfig",
        ("decompose", "contacts", "synthesize", "train"),
    ),
    "stabilize": (
        "stabilize.stage",
        "compose.config:StabilizeConfig",
        ("decompose", "contacts", "held_states", "held_policy", "release"),
    ),
    "compose": (
        "compose.stage",
        "compose.config:ComposeConfig",
        (
            "decompose",
            "contacts",
            "held_states",
            "held_policy",
            "release",
            "primitives",
            "stabilize",
        ),
    ),
    "composite": (
        "composite.stage",
        "composite.config:CompositeConfig",
        (
            "decompose",
            "contacts",
            "held_states",
            "held_policy",
            "primitives",
            "release",
            "stabilize",
            "compose",
        ),
    ),
}
"""Every stage: the module that registers it (its package is the stage's name), where its
config class lives and the stages it reads (the stage class's ``inputs``; the registry refuses
a stage whose ``config`` or ``inputs`` differ from these). The stage module is imported when
the stage is first looked up (:func:`pipeline.registry.get_stage`), so a stage's run imports
only its own code: validating every section of params.yaml imports only the config modules
(:func:`pipeline.registry.get_config`), which import no heavy library (torch, rsl-rl,
trimesh, CoACD, scipy.stats; tests/pipeline/test_lazy_stages.py checks it), and the upstream
closure and code version need no upstream stage's module."""

STAGE_MODULES = tuple(module for module, _, _ in STAGES.values())
"""The module of every stage (its package is the stage's name)."""

declare_stages(
    {name: (f"stages.{mod}", f"stages.{cfg}", ins) for name, (mod, cfg, ins) in STAGES.items()}
)
