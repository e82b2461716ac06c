"""Parameters of the train stage: shared windowing, one nested section per network."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

__all__ = [
    "MODELS",
    "ContactSection",
    "DexMoveSection",
    "TaFoSection",
    "TrainStageConfig",
]

MODELS = ("tafonet", "tafonet_no_cross", "tafonet_no_shear", "dexmove", "contact")
"""Trainable model names: TaFo-Net, its two ablations, DexMove-Policy, the contact policy."""


def _f(default, help: str, **meta):
    if isinstance(default, tuple | list) or dataclasses.is_dataclass(default):
        value = default
        return field(default_factory=lambda: value, metadata={"help": help, **meta})
    return field(default=default, metadata={"help": help, **meta})


@dataclass(frozen=True)
class TaFoSection:
    """TaFo-Net size and optimization (the two ablations share it)."""

    d_model: int = _f(32, "Finger-token width.", range=(4, 4096))
    n_heads: int = _f(2, "Attention heads of the finger-token layers.", range=(1, 64))
    spatial_dim: int = _f(16, "Marker-token width.", range=(4, 1024))
    spatial_heads: int = _f(2, "Attention heads of the spatial encoder.", range=(1, 64))
    spatial_layers: int = _f(1, "Transformer layers over the markers of a pad.", range=(1, 16))
    fusion_layers: int = _f(1, "(cross-finger, temporal) layer pairs.", range=(1, 16))
    steps: int = _f(150, "Optimizer steps.", range=(1, 10_000_000))
    batch_size: int = _f(16, "Windows per step.", range=(1, 65_536))
    lr: float = _f(1e-3, "Peak learning rate.", range=(1e-7, 1.0))


@dataclass(frozen=True)
class DexMoveSection:
    """DexMove-Policy size and optimization."""

    d_model: int = _f(64, "Token width.", range=(4, 4096))
    n_heads: int = _f(4, "Attention heads.", range=(1, 64))
    encoder_layers: int = _f(2, "Condition-encoder layers.", range=(1, 32))
    decoder_layers: int = _f(2, "Velocity-decoder layers.", range=(1, 32))
    sampler_steps: int = _f(8, "Euler steps of the flow sampler at inference.", range=(1, 256))
    steps: int = _f(800, "Optimizer steps.", range=(1, 10_000_000))
    batch_size: int = _f(64, "Windows per step.", range=(1, 65_536))
    lr: float = _f(1e-3, "Peak learning rate.", range=(1e-7, 1.0))


@dataclass(frozen=True)
class ContactSection:
    """Contact-building policy size and optimization."""

    n_points: int = _f(128, "Points per object cloud (hull vertices).", range=(8, 65_536))
    point_width: int = _f(64, "PointNet feature width.", range=(4, 4096))
    d_model: int = _f(64, "Condition and velocity-MLP width.", range=(4, 4096))
    n_blocks: int = _f(2, "Residual FiLM blocks.", range=(1, 32))
    sampler_steps: int = _f(10, "Euler steps of the flow sampler at inference.", range=(1, 256))
    steps: int = _f(500, "Optimizer steps.", range=(1, 10_000_000))
    batch_size: int = _f(64, "Samples per step.", range=(1, 65_536))
    lr: float = _f(1e-3, "Peak learning rate.", range=(1e-7, 1.0))
    rotations: int = _f(
        1,
        "Turned copies of each push configuration about the object's vertical axis "
        "(1: the data as recorded).",
        range=(1, 360),
    )


@dataclass(frozen=True)
class TrainStageConfig:
    """Every parameter of the train stage; defaults are the small default profile.

    One work item trains one model of ``models``; with ``num_shards = len(models)`` shard k
    trains ``models[k]`` (one DVC sub-stage per model).
    """

    num_shards: int = _f(
        1, "Shards over the models (len(models): one model per shard).", range=(1, len(MODELS))
    )
    seed: int = _f(
        0, "Seed of initialization, batch sampling and flow noise.", range=(0, 2**31 - 1)
    )
    models: tuple[str, ...] = _f(MODELS, "Models to train.", choices=MODELS)
    heldout_objects: tuple[str, ...] = _f(
        ("can_large",), "Objects excluded from training (the evaluate stage tests on them)."
    )
    history: int = _f(4, "H: history frames of TaFo-Net and DexMove-Policy.", range=(1, 256))
    future: int = _f(4, "Tf: forecast / action-chunk frames.", range=(1, 256))
    threads: int = _f(1, "Torch CPU threads per model (results depend on it).", range=(1, 256))
    checkpoint_every: int = _f(
        100, "Resume checkpoint every this many steps (0: only at the end).", range=(0, 10**9)
    )
    log_every: int = _f(10, "Loss-curve point every this many steps.", range=(1, 10**9))
    tafonet: TaFoSection = _f(TaFoSection(), "TaFo-Net (and its ablations).")
    dexmove: DexMoveSection = _f(DexMoveSection(), "DexMove-Policy.")
    contact: ContactSection = _f(ContactSection(), "Contact-building policy.")

    def __post_init__(self) -> None:
        if not self.models or len(set(self.models)) != len(self.models):
            raise ValueError(f"train.models must be distinct values of {MODELS}, got {self.models}")
        if self.num_shards > len(self.models):
            raise ValueError(
                f"train.num_shards={self.num_shards} exceeds the {len(self.models)} models; "
                f"valid: 1..{len(self.models)}"
            )
