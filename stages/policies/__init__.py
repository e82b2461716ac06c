"""Policy networks of dexforge: TaFo-Net, DexMove-Policy, the contact-building policy.

Modules (imports point downwards only):

- :mod:`~stages.policies.common` - errors, strict config dicts, batch checks, pose features;
- :mod:`~stages.policies.settings` - the network settings the train stage exposes, declared once;
- :mod:`~stages.policies.normalize` - per-feature statistics stored in the state dict;
- :mod:`~stages.policies.layers` - small nn building blocks;
- :mod:`~stages.policies.flow` - generic conditional flow matching: loss and K-step sampler;
- :mod:`~stages.policies.frames` - DexMove-Policy's object-centric frame (torch);
- :mod:`~stages.policies.base` - the :class:`PolicyModel` interface and the registry of kinds;
- :mod:`~stages.policies.tafonet`, :mod:`~stages.policies.dexmove_policy`,
  :mod:`~stages.policies.contact_policy` - the three networks;
- :mod:`~stages.policies.checkpoint` - state dict + JSON config, atomic, resumable;
- :mod:`~stages.policies.training` - a seeded, resumable AdamW loop over numpy arrays.

Nothing here imports :mod:`pipeline` but :mod:`pipeline.schema` (the config classes' one
validator); the train and evaluate stages import this package. Its names below are imported
when first used (``from stages.policies import TaFoNet`` works as before), so importing a
light submodule (:mod:`~stages.policies.settings`, :mod:`~stages.policies.train_config`,
:mod:`~stages.policies.errors`) does not import torch.
"""

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from stages.policies.base import MODEL_KINDS, PolicyModel, model_class
    from stages.policies.checkpoint import (
        CheckpointError,
        latest_checkpoint,
        load_model,
        save_checkpoint,
    )
    from stages.policies.common import BatchError, PolicyConfigError, PolicyError
    from stages.policies.contact_policy import ContactPolicy, ContactPolicyConfig
    from stages.policies.dexmove_policy import DexMoveAction, DexMoveConfig, DexMovePolicy
    from stages.policies.flow import flow_matching_loss, sample_flow
    from stages.policies.normalize import Normalizer, NormalizerNotFittedError
    from stages.policies.tafonet import TACTILE_CHANNELS, TaFoNet, TaFoNetConfig, TaFoPrediction
    from stages.policies.training import TrainConfig, Trainer, TrainResult

__all__ = [
    "BatchError",
    "CheckpointError",
    "ContactPolicy",
    "ContactPolicyConfig",
    "DexMoveAction",
    "DexMoveConfig",
    "DexMovePolicy",
    "MODEL_KINDS",
    "Normalizer",
    "NormalizerNotFittedError",
    "PolicyConfigError",
    "PolicyError",
    "PolicyModel",
    "TACTILE_CHANNELS",
    "TaFoNet",
    "TaFoNetConfig",
    "TaFoPrediction",
    "TrainConfig",
    "TrainResult",
    "Trainer",
    "flow_matching_loss",
    "latest_checkpoint",
    "load_model",
    "model_class",
    "sample_flow",
    "save_checkpoint",
]

_EXPORTS = {
    "stages.policies.base": ("MODEL_KINDS", "PolicyModel", "model_class"),
    "stages.policies.checkpoint": (
        "CheckpointError",
        "latest_checkpoint",
        "load_model",
        "save_checkpoint",
    ),
    "stages.policies.common": ("BatchError", "PolicyConfigError", "PolicyError"),
    "stages.policies.contact_policy": ("ContactPolicy", "ContactPolicyConfig"),
    "stages.policies.dexmove_policy": ("DexMoveAction", "DexMoveConfig", "DexMovePolicy"),
    "stages.policies.flow": ("flow_matching_loss", "sample_flow"),
    "stages.policies.normalize": ("Normalizer", "NormalizerNotFittedError"),
    "stages.policies.tafonet": ("TACTILE_CHANNELS", "TaFoNet", "TaFoNetConfig", "TaFoPrediction"),
    "stages.policies.training": ("TrainConfig", "Trainer", "TrainResult"),
}
"""The names of ``__all__`` by module, in the order the package imported them eagerly."""


def __getattr__(name: str) -> Any:
    """The first use of any name of ``__all__`` imports every module above (in order: the
    model modules register their kinds in ``MODEL_KINDS``), as importing the package did."""
    if name not in __all__:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    for module, names in _EXPORTS.items():
        mod = importlib.import_module(module)
        globals().update({n: getattr(mod, n) for n in names})
    return globals()[name]
