"""Desired forces of the forecast variants: TaFo-Net's forecasts on the training windows.

DexMove-Policy is run with TaFo-Net's forecasts as its desired forces, but the default
variants train on the recorded future forces, which the last measured force largely repeats
and which TaFo-Net's forecasts on the validation object do not resemble (docs/experiments.md,
"Do the planner's force components carry information?"). The variants of
:data:`~stages.train.config.FORECAST_VARIANTS` train on what they are given at run time:

- :func:`forecast_desired_forces` replaces every window's desired forces by the forecast of a
  trained TaFo-Net from the window's history, exactly as the planner queries it
  (:mod:`stages.relocation.planners`: the last ``H`` frames' tactile fields and object poses,
  the goal; the window's clamped frames are the planner's padding with the first frame);
- :func:`desired_force_dropout` zeroes a sample's desired forces with probability ``p`` at
  every training step, so that "desired forces 0" (no forecast) is an input of training and
  the forecast path must carry what the history does not.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch

from stages.policies import TaFoNet
from stages.train.data import SequenceArrays

__all__ = ["desired_force_dropout", "forecast_desired_forces"]


def forecast_desired_forces(
    tafonet: TaFoNet, seq: SequenceArrays, history: int, batch: int = 512
) -> np.ndarray:
    """TaFo-Net's desired forces of every window of ``seq``.  # (N, Tf, F) float32

    Args:
        tafonet: the trained TaFo-Net (its ``history`` >= ``history``, its ``future`` Tf).
        seq: the training windows (``history`` + Tf frames each).
        history: H, the windows' history frames.
        batch: windows per forward pass (memory only; the result does not depend on it
            beyond float rounding).
    """
    if history > tafonet.config.history:
        raise ValueError(
            f"the windows' history {history} exceeds TaFo-Net's history {tafonet.config.history}"
        )
    f, w = seq.frames, seq.windows[:, :history]
    goal = seq.windows[:, 0]

    def frames(key: str, idx: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(np.asarray(f[key][idx], np.float32))

    tafonet.eval()
    out = []
    for s in range(0, len(w), batch):
        idx = w[s : s + batch]
        pred = tafonet.predict(
            frames("observation.tactile", idx),
            frames("observation.object_pose_planar", idx),
            frames("observation.goal_pose", goal[s : s + batch]),
        )
        out.append(pred.forces.numpy())
    if not out:
        return np.zeros((0, tafonet.config.future, tafonet.config.n_fingers), np.float32)
    return np.concatenate(out).astype(np.float32)


def desired_force_dropout(
    p: float,
) -> Callable[[dict[str, torch.Tensor]], dict[str, torch.Tensor]] | None:
    """A training-batch transform (:class:`~stages.policies.Trainer`'s ``transform``) that
    zeroes each sample's desired forces (all frames and fingers) with probability ``p``,
    from torch's global RNG (the trainer's seeded dropout stream); None for ``p`` = 0."""
    if not 0.0 <= p < 1.0:
        raise ValueError(f"desired-force dropout must be in [0, 1), got {p}")
    if p == 0.0:
        return None

    def drop(batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        forces = batch["desired_forces"]
        keep = torch.rand(forces.shape[0]) >= p
        kept = torch.where(keep[:, None, None], forces, torch.zeros_like(forces))
        return {**batch, "desired_forces": kept}

    return drop
