"""The training-loop parameters (:class:`TrainConfig`, re-exported by
:mod:`stages.policies.training`), in a module without torch, so that the train stage's config
validates without importing it."""

from __future__ import annotations

from dataclasses import dataclass

from pipeline.schema import Validated, param
from stages.policies.errors import PolicyConfigError

__all__ = ["SCHEDULES", "TrainConfig"]

SCHEDULES = ("constant", "cosine")


@dataclass(frozen=True)
class TrainConfig(Validated, section="TrainConfig", error=PolicyConfigError):
    """Training-loop parameters."""

    steps: int = param(1000, "Optimizer steps.", range=(1, 10_000_000))
    batch_size: int = param(64, "Samples per step.", range=(1, 65_536))
    lr: float = param(3e-4, "Peak learning rate.", range=(1e-7, 1.0))
    weight_decay: float = param(
        1e-4,
        "AdamW weight decay (matrices only; not biases, norms, embeddings' bias).",
        range=(0.0, None),
    )
    schedule: str = param(
        "cosine",
        "Learning-rate schedule: constant, or cosine (decays to min_lr_ratio * lr at steps).",
        choices=SCHEDULES,
    )
    warmup_steps: int = param(0, "Linear warm-up steps from 0 to lr.", range=(0, None))
    min_lr_ratio: float = param(
        0.1, "Final learning rate of the cosine schedule as a fraction of lr.", range=(0.0, 1.0)
    )
    grad_clip: float = param(
        1.0, "Largest global gradient norm (0: no clipping).", range=(0.0, None)
    )
    seed: int = param(0, "Seed of batch sampling and of the loss noise.", range=(0, None))
    checkpoint_every: int = param(
        0,
        "Write a checkpoint every this many steps (0: only at the end); needs a checkpoint root.",
        range=(0, None),
    )
    keep_checkpoints: int = param(
        2, "Most recent training checkpoints kept on disk.", range=(1, None)
    )
    log_every: int = param(
        0, "Call the log callback every this many steps (0: never).", range=(0, None)
    )
