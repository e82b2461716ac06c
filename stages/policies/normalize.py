"""Per-feature mean/std normalization whose statistics live in the model's state dict.

A :class:`Normalizer` is an ``nn.Module`` with buffers ``mean``, ``std`` and ``fitted``, so the
statistics fitted on the training arrays travel inside every checkpoint and an evaluation run
normalizes exactly as training did. Using an unfitted normalizer is an error, not a silent
identity.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import torch
from torch import nn

from stages.policies.common import PolicyError, require

__all__ = ["NormStats", "Normalizer", "NormalizerNotFittedError"]


class NormalizerNotFittedError(PolicyError):
    """A model's normalization statistics were used before :meth:`Normalizer.fit`."""


class NormStats(NamedTuple):
    """Fitted statistics of one normalizer."""

    mean: np.ndarray  # (*feature_shape)
    std: np.ndarray  # (*feature_shape)


class Normalizer(nn.Module):
    """``(x - mean) / std`` over the trailing ``feature_shape`` dims of its inputs.

    Args:
        feature_shape: shape of one feature vector, e.g. ``(4,)`` for the tactile channels; the
            statistics are pooled over every leading dim of the fitted array.
        name: used in error messages.
        min_std: features whose std is below this keep std 1 (constant features would
            otherwise blow up), in the features' own units.
    """

    mean: torch.Tensor
    std: torch.Tensor
    fitted: torch.Tensor

    def __init__(self, feature_shape: Sequence[int], name: str, min_std: float = 1e-8) -> None:
        super().__init__()
        shape = tuple(int(s) for s in feature_shape)
        require(
            len(shape) > 0 and all(s > 0 for s in shape),
            "feature_shape",
            shape,
            "a non-empty tuple of positive ints",
        )
        require(min_std >= 0.0, "min_std", min_std, "a value >= 0")
        self.feature_shape = shape
        self.name = name
        self.min_std = float(min_std)
        self.register_buffer("mean", torch.zeros(shape))
        self.register_buffer("std", torch.ones(shape))
        self.register_buffer("fitted", torch.zeros((), dtype=torch.bool))

    def fit(
        self, x: np.ndarray | torch.Tensor, identity: Sequence[int] | np.ndarray = ()
    ) -> Normalizer:
        """Fit mean and std on ``x``; return ``self``.

        Args:
            x: samples, any leading shape.  # (..., *feature_shape)
            identity: indices into the flattened feature vector left unnormalized (mean 0, std
                1), e.g. binary contact flags.

        Raises:
            PolicyError: if ``x`` has the wrong trailing shape, no samples or non-finite values.
        """
        arr = x.detach().cpu().numpy() if isinstance(x, torch.Tensor) else np.asarray(x)
        nd = len(self.feature_shape)
        if arr.ndim < nd + 1 or tuple(arr.shape[-nd:]) != self.feature_shape:
            raise PolicyError(
                f"normalizer {self.name!r}: array of shape {arr.shape} does not end in "
                f"{self.feature_shape} with at least one leading dim"
            )
        flat = arr.reshape(-1, int(np.prod(self.feature_shape))).astype(np.float64)
        if flat.shape[0] == 0:
            raise PolicyError(f"normalizer {self.name!r}: cannot fit on zero samples")
        if not np.isfinite(flat).all():
            raise PolicyError(f"normalizer {self.name!r}: array holds NaN or inf")
        mean = flat.mean(axis=0)
        std = flat.std(axis=0)
        std = np.where(std > self.min_std, std, 1.0)
        idx = np.asarray(identity, dtype=np.int64).reshape(-1)
        if idx.size and (idx.min() < 0 or idx.max() >= mean.size):
            raise PolicyError(
                f"normalizer {self.name!r}: identity indices {idx.tolist()} out of range "
                f"[0, {mean.size})"
            )
        mean[idx], std[idx] = 0.0, 1.0
        self.mean.copy_(torch.from_numpy(mean.reshape(self.feature_shape)))
        self.std.copy_(torch.from_numpy(std.reshape(self.feature_shape)))
        self.fitted.fill_(True)
        return self

    def _check(self) -> None:
        if not bool(self.fitted):
            raise NormalizerNotFittedError(
                f"normalizer {self.name!r} is not fitted; call the model's fit_normalization() "
                f"on the training arrays (or load a checkpoint) first"
            )

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        """Normalized ``x``.  # (..., *feature_shape)"""
        self._check()
        return (x - self.mean) / self.std

    def denormalize(self, z: torch.Tensor) -> torch.Tensor:
        """Inverse of :meth:`normalize`.  # (..., *feature_shape)"""
        self._check()
        return z * self.std + self.mean

    def stats(self) -> NormStats:
        """The fitted statistics as numpy arrays."""
        self._check()
        return NormStats(self.mean.numpy().copy(), self.std.numpy().copy())

    def extra_repr(self) -> str:
        return f"name={self.name!r}, feature_shape={self.feature_shape}"
