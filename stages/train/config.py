"""Parameters of the train stage: shared windowing, one nested section per network."""

from __future__ import annotations

from dataclasses import dataclass

from pipeline.config import Validated, param
from pipeline.schema import retuned
from stages.policies.settings import ContactSettings, DexMoveSettings, TaFoNetSettings
from stages.policies.train_config import TrainConfig

__all__ = [
    "CLOUD_KINDS",
    "DEFAULT_MODELS",
    "DEXMOVE_VARIANTS",
    "FORECAST_VARIANTS",
    "MODELS",
    "ContactSection",
    "DexMoveSection",
    "TaFoSection",
    "TrainStageConfig",
]

MODELS = (
    "tafonet",
    "tafonet_no_cross",
    "tafonet_no_shear",
    "dexmove",
    "contact",
    "dexmove_no_force",
    "dexmove_no_tactile",
    "dexmove_desired_only",
    "dexmove_forecast",
    "dexmove_forecast_desired_only",
)
"""Trainable model names: TaFo-Net, its two ablations, DexMove-Policy, the contact policy, and
DexMove-Policy's two ablations (trained on the same data with the same ``train.dexmove``
section): without TaFo-Net's desired forces, and without any tactile input (no desired
forces, the history's contact flags and forces zeroed); and experiments: with the desired
forces but no measured contacts or forces (``dexmove_desired_only``), and trained on
TaFo-Net's own forecasts as desired forces (:data:`FORECAST_VARIANTS`)."""

CLOUD_KINDS = ("hull", "observed")
"""Training clouds: the collision hulls' vertices (one per object), or observed ones
(:mod:`stages.train.clouds`)."""

DEFAULT_MODELS = MODELS[:5]
"""The models of the default profile (the DexMove ablations cost a DexMove training each:
params.yaml's study and full profiles add them)."""

DEXMOVE_VARIANTS = {
    "dexmove": {"use_desired_forces": True, "tactile_history": True},
    "dexmove_no_force": {"use_desired_forces": False, "tactile_history": True},
    "dexmove_no_tactile": {"use_desired_forces": False, "tactile_history": False},
    # a design experiment (docs/experiments.md, "Do the desired forces carry information"):
    # the measured forces withheld, so TaFo-Net's desired forces are the only force input
    "dexmove_desired_only": {"use_desired_forces": True, "tactile_history": False},
    # design experiments (docs/experiments.md, "Trained on TaFo-Net's forecasts"): the inputs
    # of dexmove / dexmove_desired_only, the desired forces of training TaFo-Net's forecasts
    "dexmove_forecast": {"use_desired_forces": True, "tactile_history": True},
    "dexmove_forecast_desired_only": {"use_desired_forces": True, "tactile_history": False},
}
"""DexMove-Policy's model names and the inputs each conditions on."""

FORECAST_VARIANTS = {
    "dexmove_forecast": "tafonet",
    "dexmove_forecast_desired_only": "tafonet",
}
"""DexMove-Policy variants whose training desired forces are a TaFo-Net's forecasts (the input
the planner gives it at evaluation) instead of the recorded future forces, with
``train.dexmove.forecast_dropout``: variant -> that TaFo-Net's model name. The variant's work
item trains the TaFo-Net itself, exactly as that model's own work item does (the same arrays,
``train.tafonet`` section, seed and threads: the same weights), so an artifact stays a pure
function of its params, upstream artifacts and code (stages/train/forecasts.py)."""


@dataclass(frozen=True)
class TaFoSection(TaFoNetSettings, section="train.tafonet"):
    """TaFo-Net (the two ablations share it): its size, optimization and data."""

    steps: int = retuned(TrainConfig, "steps", 600)
    batch_size: int = retuned(TrainConfig, "batch_size", 32)
    lr: float = retuned(TrainConfig, "lr", 1e-3)
    demos: bool = param(
        True,
        "Also train on DexMove-Policy's scripted demonstrations (dexmove.demos_per_object): "
        "the forces of the pinches it must forecast at evaluation (false: synthesized pushes "
        "only).",
    )


@dataclass(frozen=True)
class DexMoveSection(DexMoveSettings, section="train.dexmove"):
    """DexMove-Policy: its size, optimization, demonstrations and DAgger round."""

    steps: int = retuned(TrainConfig, "steps", 4000)
    batch_size: int = retuned(TrainConfig, "batch_size", 64)
    lr: float = retuned(TrainConfig, "lr", 1e-3)
    rotations: int = param(
        1,
        "Copies of every window with the scene turned about the vertical by 2 pi k / rotations "
        "(1: the data as recorded; with object_frame the policy is invariant to such turns).",
        range=(1, 360),
    )
    demos_per_object: int = param(
        128,
        "Closed-loop demonstrations of the scripted privileged controller per training object "
        "added to the synthesized windows (successful rollouts only; 0: none).",
        range=(0, 100_000),
    )
    demo_max_time: float = param(
        2.0, "Time limit of a demonstration rollout [s].", range=(0.05, 120.0)
    )
    demo_fitted_every: int = param(
        2,
        "Every this many pinch demonstrations of an object start from a placement refitted by "
        "the evaluation's pinch fitter (the demonstration's starting pinch turned and shifted "
        "at random) instead of the contacts artifact's (0: never).",
        range=(0, 100_000),
    )
    demo_grasps: str = param(
        "best",
        "Which grasp configuration a pinch demonstration of an object starts from: best (the "
        "scripted expert's choice, the most fingers touching) or each (the object's grasp "
        "configurations in turn, the placements the contact-building policy is trained to "
        "sample: DexMove-Policy then learns to carry from every one of them).",
        choices=("best", "each"),
    )
    opening_frames: int = param(
        4,
        "Frames at the start of each demonstration whose windows count opening_weight times "
        "(the pinch closure: stages/train/opening.py).",
        range=(0, 10_000),
    )
    opening_weight: int = param(
        4,
        "How often a demonstration's opening window counts in DexMove-Policy's training (1: "
        "as every other window; the learned chain closes the fingers itself: "
        "docs/experiments.md).",
        range=(1, 1000),
    )
    dagger_per_object: int = param(
        0,
        "DAgger round (stages/train/dagger.py): rollouts per pinchable training object of the "
        "trained policy from randomized pinch placements, finished by the scripted expert from "
        "a random re-plan on; the successes' expert part is added and the policy fine-tuned "
        "(0: no round).",
        range=(0, 100_000),
    )
    dagger_takeover: int = param(
        12,
        "Most re-plans of the policy before the expert takes over (uniform from 1).",
        range=(1, 10_000),
    )
    dagger_steps: int = param(
        2000, "Fine-tuning optimizer steps of the DAgger round.", range=(1, 10_000_000)
    )
    forecast_dropout: float = param(
        0.2,
        "The forecast variants (dexmove_forecast*) only: the probability that a training "
        "sample's desired forces are all zeroed, drawn afresh per sample and step (0 is what "
        "a planner without a forecast feeds, so the zero-force control is an input seen in "
        "training; the recorded-force variants train without it). 0.2: the usual "
        "condition-dropout rate of classifier-free guidance, set before any evaluation.",
        range=(0.0, 0.95),
    )


@dataclass(frozen=True)
class ContactSection(ContactSettings, section="train.contact"):
    """The contact-building policy: its size, optimization and training placements."""

    steps: int = retuned(TrainConfig, "steps", 4000)
    batch_size: int = retuned(TrainConfig, "batch_size", 64)
    lr: float = retuned(TrainConfig, "lr", 1e-3)
    rotations: int = param(
        8,
        "Turned copies of each push configuration about the object's vertical axis "
        "(1: the data as recorded).",
        range=(1, 360),
    )
    all_push_configs: bool = param(
        True,
        "Also train on the contacts artifact's push configurations that were not synthesized "
        "(goal: the push they afford, synthesize.distance along the mean inward contact "
        "normal); false: synthesized configurations only.",
    )
    expert_placements: int = param(
        8,
        "Per grasp-mode configuration of a training object: this many placements of the "
        "scripted expert (its caging pinch, turned onto random evaluation-like goals); objects "
        "with such a pinch then train on these instead of their push configurations (the "
        "expert and its demonstrations use the pinch there). 0: push configurations only.",
        range=(0, 10_000),
    )
    expert_grasps: str = param(
        "best",
        "Which grasp configuration an expert placement is made from: each (every grasp "
        "configuration of the object in turn, expert_placements goals each) or best (the "
        "expert's own choice for the goal, the grasp DexMove's demonstrations start from; the "
        "same number of goals).",
        choices=("each", "best"),
    )
    cloud: str = param(
        "hull",
        "Training clouds: hull (the collision hulls' vertices, one fixed cloud per object) or "
        "observed (a fresh cloud per sample drawn as evaluate draws its observed one: by area "
        "on the visual mesh, with cloud_noise; stages/train/clouds.py).",
        choices=CLOUD_KINDS,
    )
    cloud_noise: float = param(
        0.002,
        "Gaussian noise per coordinate of the observed training clouds [m] (evaluate's "
        "cloud_noise is the evaluation's).",
        range=(0.0, 0.05),
    )


@dataclass(frozen=True)
class TrainStageConfig(Validated, section="train"):
    """Every parameter of the train stage; the defaults are params.yaml's default profile.

    One work item trains one model of ``models``; with ``num_shards = len(models)`` shard k
    trains ``models[k]`` (one DVC sub-stage per model).
    """

    num_shards: int = param(
        len(DEFAULT_MODELS),
        "Shards over the models (len(models): one model per shard).",
        range=(1, len(MODELS)),
    )
    seed: int = param(
        0, "Seed of initialization, batch sampling and flow noise.", range=(0, 2**31 - 1)
    )
    models: tuple[str, ...] = param(
        DEFAULT_MODELS,
        "Models to train (dexmove_no_force, dexmove_no_tactile: DexMove-Policy trained without "
        "desired forces / without tactile input, for evaluate's no_desired_force / no_tactile).",
        choices=MODELS,
    )
    history: int = param(4, "H: history frames of TaFo-Net and DexMove-Policy.", range=(1, 256))
    future: int = param(4, "Tf: forecast / action-chunk frames.", range=(1, 256))
    threads: int = param(1, "Torch CPU threads per model (results depend on it).", range=(1, 256))
    checkpoint_every: int = param(
        100, "Resume checkpoint every this many steps (0: only at the end).", range=(0, 10**9)
    )
    log_every: int = param(10, "Loss-curve point every this many steps.", range=(1, 10**9))
    tafonet: TaFoSection = param(TaFoSection(), "TaFo-Net (and its ablations).")
    dexmove: DexMoveSection = param(DexMoveSection(), "DexMove-Policy.")
    contact: ContactSection = param(ContactSection(), "Contact-building policy.")

    def check(self) -> None:
        if not self.models or len(set(self.models)) != len(self.models):
            raise ValueError(f"train.models must be distinct values of {MODELS}, got {self.models}")
        forecast = [m for m in self.models if m in FORECAST_VARIANTS]
        if forecast and self.dexmove.dagger_per_object:
            raise ValueError(
                f"train.models {forecast} train on TaFo-Net's forecasts, but "
                f"train.dexmove.dagger_per_object={self.dexmove.dagger_per_object} adds windows "
                "with recorded desired forces; set it to 0 for them"
            )
        if self.num_shards > len(self.models):
            raise ValueError(
                f"train.num_shards={self.num_shards} exceeds the {len(self.models)} models; "
                f"valid: 1..{len(self.models)}"
            )
