"""Model checkpoints: a torch state dict plus a JSON config, written atomically.

A checkpoint is a directory::

    config.json       {"format": 1, "kind": "tafonet", "config": {...}, "extra": {...}}
    model.pt          the model's state dict (parameters, buffers, normalization statistics)
    train_state.pt    optional: optimizer state, step, RNG states, loss history

It is written under a temporary name and renamed into place, so a crash never leaves a partial
checkpoint under the final name. :func:`load_model` rebuilds the model from ``config.json``
alone (through the registry of :mod:`stages.policies.base`) and loads the state dict strictly.
Training checkpoints live in ``<root>/step_XXXXXXXX``; :func:`latest_checkpoint` finds the last
complete one.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import torch

# Importing the model modules registers their kinds for load_model.
from stages.policies import contact_policy, dexmove_policy, tafonet  # noqa: F401
from stages.policies.base import PolicyModel, model_class
from stages.policies.common import PolicyError, config_from_dict, config_to_dict

__all__ = [
    "CHECKPOINT_FORMAT",
    "CONFIG_FILE",
    "CheckpointError",
    "MODEL_FILE",
    "TRAIN_STATE_FILE",
    "latest_checkpoint",
    "load_model",
    "load_model_state",
    "load_train_state",
    "read_config",
    "save_checkpoint",
    "step_dir",
]

CHECKPOINT_FORMAT = 1
CONFIG_FILE = "config.json"
MODEL_FILE = "model.pt"
TRAIN_STATE_FILE = "train_state.pt"
_STEP_PREFIX = "step_"


class CheckpointError(PolicyError):
    """A missing, incomplete or incompatible checkpoint (the message names the path)."""


def _write_atomic_dir(final: Path, write: Callable[[Path], None]) -> Path:
    final = Path(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = final.parent / f".{final.name}.tmp-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    write(tmp)
    if final.exists():
        old = final.parent / f".{final.name}.old-{os.getpid()}"
        os.replace(final, old)
        os.replace(tmp, final)
        shutil.rmtree(old)
    else:
        os.replace(tmp, final)
    return final


def save_checkpoint(
    directory: str | Path,
    model: PolicyModel,
    train_state: Mapping[str, Any] | None = None,
    extra: Mapping[str, Any] | None = None,
) -> Path:
    """Write ``model`` (and optionally its training state) as a checkpoint directory.

    Args:
        directory: checkpoint directory; replaced atomically if it exists.
        model: a registered :class:`~stages.policies.base.PolicyModel`.
        train_state: picklable-by-torch training state (optimizer state dict, step, RNG
            states, losses), saved as ``train_state.pt``.
        extra: JSON-serializable metadata stored under ``"extra"`` in ``config.json``.

    Returns:
        The checkpoint directory.
    """
    if not isinstance(model, PolicyModel) or not model.kind:
        raise CheckpointError(f"cannot checkpoint {type(model).__name__}: not a PolicyModel")
    meta = {
        "format": CHECKPOINT_FORMAT,
        "kind": model.kind,
        "config": config_to_dict(model.config),
        "extra": dict(extra or {}),
    }
    text = json.dumps(meta, indent=2, sort_keys=True)

    def write(tmp: Path) -> None:
        torch.save(model.state_dict(), tmp / MODEL_FILE)
        if train_state is not None:
            torch.save(dict(train_state), tmp / TRAIN_STATE_FILE)
        (tmp / CONFIG_FILE).write_text(text + "\n")

    return _write_atomic_dir(Path(directory), write)


def read_config(directory: str | Path) -> dict[str, Any]:
    """The parsed ``config.json`` of a checkpoint (format checked)."""
    path = Path(directory) / CONFIG_FILE
    if not path.is_file():
        raise CheckpointError(f"checkpoint config {path} does not exist")
    try:
        meta = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise CheckpointError(f"checkpoint config {path} is not valid JSON: {exc}") from None
    if meta.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(
            f"checkpoint {path} has format {meta.get('format')!r}; this code reads format "
            f"{CHECKPOINT_FORMAT}"
        )
    return meta


def _load(path: Path) -> Any:
    if not path.is_file():
        raise CheckpointError(f"checkpoint file {path} does not exist")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # a corrupt or truncated file
        raise CheckpointError(f"checkpoint file {path} cannot be read: {exc}") from None


def load_model(directory: str | Path) -> PolicyModel:
    """Rebuild the model saved in ``directory`` from its JSON config and state dict (eval mode)."""
    directory = Path(directory)
    meta = read_config(directory)
    cls = model_class(meta["kind"])
    # save() writes every field of the config: one missing was written by older code, whose
    # meaning of the missing setting this code's default need not be (a silent misload)
    missing = sorted(
        f.name for f in dataclasses.fields(cls.config_cls) if f.name not in meta["config"]
    )
    if missing:
        raise CheckpointError(
            f"checkpoint {directory} predates the settings {missing} of its {meta['kind']} "
            "config (written by older code); retrain it (python -m pipeline.stage train --force)"
        )
    config = config_from_dict(cls.config_cls, meta["config"])
    state = _load(directory / MODEL_FILE)
    try:
        model = cls.from_state_dict(config, state)
    except RuntimeError as exc:
        msg = f"{directory / MODEL_FILE} does not match its config: {exc}"
        raise CheckpointError(msg) from None
    return model.eval()


def load_model_state(directory: str | Path) -> dict[str, torch.Tensor]:
    """The model state dict saved in a checkpoint."""
    return _load(Path(directory) / MODEL_FILE)


def load_train_state(directory: str | Path) -> dict[str, Any]:
    """The training state saved with a checkpoint."""
    return _load(Path(directory) / TRAIN_STATE_FILE)


def step_dir(root: str | Path, step: int) -> Path:
    """The training checkpoint directory of ``step`` under ``root``."""
    return Path(root) / f"{_STEP_PREFIX}{step:08d}"


def latest_checkpoint(root: str | Path) -> Path | None:
    """The complete training checkpoint with the highest step under ``root``, or None."""
    root = Path(root)
    if not root.is_dir():
        return None
    found = []
    for p in root.iterdir():
        if p.is_dir() and p.name.startswith(_STEP_PREFIX) and p.name[len(_STEP_PREFIX) :].isdigit():
            if all((p / f).is_file() for f in (CONFIG_FILE, MODEL_FILE, TRAIN_STATE_FILE)):
                found.append(p)
    return max(found, key=lambda p: int(p.name[len(_STEP_PREFIX) :])) if found else None
