"""A small, deterministic, resumable training loop over in-memory numpy arrays.

The :class:`Trainer` draws batches (with replacement) from a seeded ``numpy`` generator, feeds a
seeded ``torch.Generator`` to the model's loss for the flow noise, optimizes with AdamW under a
constant or cosine learning-rate schedule (optional linear warm-up), and can checkpoint and
resume. The learning rate is a pure function of the step, and the checkpoint holds the optimizer
state, the three generators (batches, flow noise, dropout) and the loss history, so a run
interrupted after any checkpoint and resumed reproduces the uninterrupted run bit for bit (same
thread count). The trainer never reads or changes torch's global RNG.
"""

from __future__ import annotations

import math
import shutil
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import torch

from stages.policies import checkpoint as ckpt
from stages.policies.base import PolicyModel
from stages.policies.common import (
    PolicyError,
    config_from_dict,
    config_to_dict,
    require,
)
from stages.policies.train_config import SCHEDULES, TrainConfig

__all__ = ["SCHEDULES", "ArrayDataset", "TrainConfig", "TrainResult", "Trainer", "lr_at"]

# Fields that may change between an interrupted run and its resumption.
_RESUMABLE_CHANGES = ("steps", "checkpoint_every", "keep_checkpoints", "log_every")


def lr_at(config: TrainConfig, step: int) -> float:
    """Learning rate of optimizer step ``step`` (0-based)."""
    if step < config.warmup_steps:
        return config.lr * (step + 1) / config.warmup_steps
    if config.schedule == "constant":
        return config.lr
    span = max(config.steps - config.warmup_steps, 1)
    progress = min((step - config.warmup_steps) / span, 1.0)
    floor = config.min_lr_ratio
    return config.lr * (floor + (1.0 - floor) * 0.5 * (1.0 + math.cos(math.pi * progress)))


class ArrayDataset:
    """Named numpy arrays with a common leading sample dimension.

    Args:
        arrays: name -> array of shape ``(N, ...)``; converted to float32 batches.
    """

    def __init__(self, arrays: Mapping[str, np.ndarray]) -> None:
        if not arrays:
            raise PolicyError("ArrayDataset needs at least one array")
        self.arrays = {k: np.asarray(v) for k, v in arrays.items()}
        sizes = {k: v.shape[0] if v.ndim else None for k, v in self.arrays.items()}
        n = next(iter(sizes.values()))
        if n is None or n == 0 or any(s != n for s in sizes.values()):
            raise PolicyError(
                f"ArrayDataset arrays need one common, non-zero leading size; got {sizes}"
            )
        self.size = int(n)

    def __len__(self) -> int:
        return self.size

    def batch(self, indices: np.ndarray) -> dict[str, torch.Tensor]:
        """float32 tensors of the samples at ``indices``."""
        return {
            k: torch.from_numpy(np.ascontiguousarray(v[indices], dtype=np.float32))
            for k, v in self.arrays.items()
        }


class TrainResult(NamedTuple):
    """What a :meth:`Trainer.run` ended with."""

    step: int
    losses: list[float]
    checkpoint: Path | None


class Trainer:
    """Trains one :class:`~stages.policies.base.PolicyModel` on a dict of arrays.

    Args:
        model: the model; its normalization must already be fitted
            (``model.fit_normalization(arrays)``).
        arrays: training arrays keyed as ``model.batch_spec()``.
        config: loop parameters.
        checkpoint_root: directory of the ``step_XXXXXXXX`` checkpoints (None: no checkpoints).
        log: callback receiving ``{"step", "loss", "lr", "samples_per_s"}`` every
            ``config.log_every`` steps.
        transform: applied to every training batch before the loss (e.g. input dropout),
            inside the trainer's own RNG scope: its draws from torch's global RNG come from the
            trainer's dropout stream, so they are seeded and resume bit for bit (None: the
            batch as drawn).
    """

    def __init__(
        self,
        model: PolicyModel,
        arrays: Mapping[str, np.ndarray],
        config: TrainConfig,
        checkpoint_root: str | Path | None = None,
        log: Callable[[dict[str, float]], None] | None = None,
        transform: Callable[[dict[str, torch.Tensor]], dict[str, torch.Tensor]] | None = None,
    ) -> None:
        require(isinstance(config, TrainConfig), "config", type(config), "a TrainConfig")
        if config.checkpoint_every and checkpoint_root is None:
            raise PolicyError("TrainConfig.checkpoint_every > 0 needs a checkpoint_root")
        self.model = model
        self.config = config
        missing = [k for k in model.batch_spec() if k not in arrays]
        if missing:
            raise PolicyError(f"{model.kind} training arrays lack key(s) {missing}")
        self.data = ArrayDataset({k: arrays[k] for k in model.batch_spec()})
        self.checkpoint_root = None if checkpoint_root is None else Path(checkpoint_root)
        self.log = log
        self.transform = transform
        decay = [p for p in model.parameters() if p.requires_grad and p.dim() >= 2]
        no_decay = [p for p in model.parameters() if p.requires_grad and p.dim() < 2]
        self.optimizer = torch.optim.AdamW(
            [
                {"params": decay, "weight_decay": config.weight_decay},
                {"params": no_decay, "weight_decay": 0.0},
            ],
            lr=lr_at(config, 0),
        )
        self.rng = np.random.Generator(np.random.PCG64(config.seed))
        self.noise = torch.Generator().manual_seed(config.seed)
        # torch's global RNG drives dropout; the trainer keeps its own copy of it so that a run
        # neither depends on nor disturbs the caller's global state.
        self.dropout_rng = torch.Generator().manual_seed(config.seed + 1).get_state()
        self.step = 0
        self.losses: list[float] = []

    def train_step(self) -> float:
        """One optimizer step on a fresh batch; returns its loss."""
        self.model.train()
        idx = self.rng.integers(0, len(self.data), size=self.config.batch_size)
        batch = self.data.batch(idx)
        lr = lr_at(self.config, self.step)
        for group in self.optimizer.param_groups:
            group["lr"] = lr
        self.optimizer.zero_grad(set_to_none=True)
        with torch.random.fork_rng(devices=[]):
            torch.set_rng_state(self.dropout_rng)
            if self.transform is not None:
                batch = self.transform(batch)
            loss = self.model.loss(batch, self.noise)
            if not torch.isfinite(loss):
                raise PolicyError(f"training loss became {loss.item()} at step {self.step}")
            loss.backward()
            self.dropout_rng = torch.get_rng_state()
        if self.config.grad_clip > 0.0:
            torch.nn.utils.clip_grad_norm_(self.model.parameters(), self.config.grad_clip)
        self.optimizer.step()
        self.step += 1
        self.losses.append(float(loss.detach()))
        return self.losses[-1]

    def run(self, until: int | None = None) -> TrainResult:
        """Train up to step ``until`` (default ``config.steps``), checkpointing as configured."""
        end = self.config.steps if until is None else min(until, self.config.steps)
        c = self.config
        saved = None
        t0, s0 = time.perf_counter(), self.step
        while self.step < end:
            loss = self.train_step()
            if c.log_every and self.log is not None and self.step % c.log_every == 0:
                rate = (self.step - s0) * c.batch_size / max(time.perf_counter() - t0, 1e-9)
                self.log(
                    {
                        "step": self.step,
                        "loss": loss,
                        "lr": lr_at(c, self.step - 1),
                        "samples_per_s": rate,
                    }
                )
            if c.checkpoint_every and self.step % c.checkpoint_every == 0:
                saved = self.save()
        if self.checkpoint_root is not None and (saved is None or saved != self._dir()):
            saved = self.save()
        self.model.eval()
        return TrainResult(self.step, list(self.losses), saved)

    def _dir(self) -> Path:
        assert self.checkpoint_root is not None
        return ckpt.step_dir(self.checkpoint_root, self.step)

    def state(self) -> dict[str, Any]:
        """The resumable training state (without the model)."""
        return {
            "step": self.step,
            "optimizer": self.optimizer.state_dict(),
            "numpy_rng": self.rng.bit_generator.state,
            "noise_rng": self.noise.get_state(),
            "dropout_rng": self.dropout_rng,
            "losses": list(self.losses),
            "train_config": config_to_dict(self.config),
        }

    def save(self) -> Path:
        """Checkpoint model and training state under ``checkpoint_root``; prune old ones."""
        if self.checkpoint_root is None:
            raise PolicyError("Trainer.save needs a checkpoint_root")
        path = ckpt.save_checkpoint(
            self._dir(),
            self.model,
            self.state(),
            extra={"step": self.step, "train_config": config_to_dict(self.config)},
        )
        done = sorted(p for p in self.checkpoint_root.glob("step_*") if p.is_dir())
        for old in done[: -self.config.keep_checkpoints]:
            if old != path:
                shutil.rmtree(old)
        return path

    def resume(self, path: str | Path | None = None) -> bool:
        """Restore model and training state from ``path`` or the latest checkpoint.

        Returns:
            True if a checkpoint was restored, False if none exists (a fresh start).

        Raises:
            CheckpointError: if the checkpoint's model or training config differs from this run
                (beyond ``steps``, ``checkpoint_every``, ``keep_checkpoints``, ``log_every``).
        """
        if path is None:
            if self.checkpoint_root is None:
                return False
            path = ckpt.latest_checkpoint(self.checkpoint_root)
            if path is None:
                return False
        path = Path(path)
        meta = ckpt.read_config(path)
        mine = config_to_dict(self.model.config)
        if meta["kind"] != self.model.kind or meta["config"] != mine:
            raise ckpt.CheckpointError(
                f"checkpoint {path} holds a {meta['kind']} model with config {meta['config']}; "
                f"this run trains a {self.model.kind} with {mine}"
            )
        state = ckpt.load_train_state(path)
        theirs = config_from_dict(TrainConfig, state["train_config"])
        diff = [
            k
            for k, v in config_to_dict(theirs).items()
            if k not in _RESUMABLE_CHANGES and v != getattr(self.config, k)
        ]
        if diff:
            raise ckpt.CheckpointError(
                f"checkpoint {path} was trained with different TrainConfig {diff}; resume needs "
                f"the same values (only {list(_RESUMABLE_CHANGES)} may change)"
            )
        self.model.load_state_dict(ckpt.load_model_state(path))
        self.optimizer.load_state_dict(state["optimizer"])
        self.rng.bit_generator.state = state["numpy_rng"]
        self.noise.set_state(state["noise_rng"])
        self.dropout_rng = state["dropout_rng"]
        self.step = int(state["step"])
        self.losses = list(state["losses"])
        return True
