"""The small interface every trainable policy network implements, and the registry of kinds.

A :class:`PolicyModel` is built from one frozen config dataclass, takes batches as
``dict[str, Tensor]`` whose per-sample shapes :meth:`PolicyModel.batch_spec` declares, fits its
normalization statistics from numpy arrays with the same keys, and returns a scalar training
loss. That is all :mod:`stages.policies.training` and :mod:`stages.policies.checkpoint` rely on.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Mapping
from typing import Any, ClassVar

import numpy as np
import torch
from torch import nn

from stages.policies.common import PolicyError, check_batch

__all__ = [
    "MODEL_KINDS",
    "PolicyModel",
    "UnknownModelKindError",
    "as_tensor_dict",
    "model_class",
    "seeded",
]

MODEL_KINDS: dict[str, type[PolicyModel]] = {}


class UnknownModelKindError(PolicyError):
    """A checkpoint or config names a model kind that is not registered."""


def model_class(kind: str) -> type[PolicyModel]:
    """The registered model class for ``kind`` (e.g. ``"tafonet"``)."""
    if kind not in MODEL_KINDS:
        raise UnknownModelKindError(
            f"unknown policy model kind {kind!r}; registered kinds are {sorted(MODEL_KINDS)}"
        )
    return MODEL_KINDS[kind]


class PolicyModel(nn.Module):
    """Base class: a config-built network with a flow/regression loss and stored normalization.

    Subclasses set ``kind`` (registry name) and ``config_cls`` and implement :meth:`batch_spec`,
    :meth:`fit_normalization` and :meth:`loss`.
    """

    kind: ClassVar[str] = ""
    config_cls: ClassVar[type]
    config: Any

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if cls.kind:
            MODEL_KINDS[cls.kind] = cls

    def batch_spec(self) -> dict[str, tuple[int, ...]]:
        """Training-batch key -> per-sample shape (the batch dim excluded)."""
        raise NotImplementedError

    def check_batch(self, batch: Mapping[str, torch.Tensor], keys: tuple[str, ...]) -> int:
        """Validate the ``keys`` of ``batch`` against :meth:`batch_spec`; return the batch size."""
        spec = self.batch_spec()
        return check_batch(batch, {k: spec[k] for k in keys if k in spec}, self.kind, keys)

    def fit_normalization(self, arrays: Mapping[str, np.ndarray]) -> None:
        """Fit every normalizer of the model from training arrays keyed as :meth:`batch_spec`."""
        raise NotImplementedError

    def loss(
        self, batch: Mapping[str, torch.Tensor], generator: torch.Generator | None = None
    ) -> torch.Tensor:
        """Scalar training loss of one batch; ``generator`` drives any noise it draws."""
        raise NotImplementedError

    @classmethod
    def from_state_dict(cls, config: Any, state: Mapping[str, torch.Tensor]) -> PolicyModel:
        """Rebuild a model from its config and a state dict (strict)."""
        model = cls(config)
        model.load_state_dict(state)
        return model

    def n_parameters(self) -> int:
        """Number of trainable parameters."""
        return sum(p.numel() for p in self.parameters() if p.requires_grad)


def as_tensor_dict(arrays: Mapping[str, np.ndarray], keys: tuple[str, ...]) -> dict[str, Any]:
    """float32 tensors of the named numpy arrays (a missing key is a clear error)."""
    missing = [k for k in keys if k not in arrays]
    if missing:
        raise PolicyError(f"arrays lack key(s) {missing}; needed: {list(keys)}")
    return {k: torch.as_tensor(np.asarray(arrays[k], dtype=np.float32)) for k in keys}


@contextlib.contextmanager
def seeded(seed: int) -> Iterator[None]:
    """Run the block with torch's CPU RNG seeded by ``seed``, restoring the global state after.

    Models build their parameters inside it, so initialization depends only on the config's
    ``init_seed`` and never disturbs (or depends on) the caller's RNG.
    """
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        yield
