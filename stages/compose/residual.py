"""A trained residual as a :class:`~stages.compose.protocol.ResidualPolicy`, and its files.

The policy is rsl-rl's actor (an ``MLPModel`` with its empirical observation normalizer and a
Gaussian head), evaluated deterministically: the Gaussian's mean, clipped to ``[-1, 1]`` (the
environment scales it by its per-joint bound). A residual directory holds::

    residual.pt     the actor's state dict (torch.save; loaded with weights_only)
    residual.json   {format, obs_dim, act_dim, network: {hidden_dims, activation,
                    obs_normalization, init_std}, meta: {...what it was trained for}}

:func:`load_residual` checks both against each other and names what is wrong in one line.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
from rsl_rl.models import MLPModel
from tensordict import TensorDict

from stages.compose.ppo import OBS_GROUP, PPOParams, actor_config

__all__ = [
    "CONFIG_FILE",
    "MODEL_FILE",
    "ResidualCheckpointError",
    "TrainedResidual",
    "load_residual",
    "save_residual",
]

MODEL_FILE = "residual.pt"
CONFIG_FILE = "residual.json"
FORMAT = "dexforge-residual-1"
NETWORK_KEYS = ("hidden_dims", "activation", "obs_normalization", "init_std")


class ResidualCheckpointError(ValueError):
    """A residual directory that is missing, corrupt or does not match its config."""


def _network(network: Mapping[str, Any], obs_dim: int, act_dim: int) -> MLPModel:
    p = PPOParams(**{k: tuple(v) if k == "hidden_dims" else v for k, v in network.items()})
    cfg = actor_config(p)
    cfg.pop("class_name")
    template = TensorDict({OBS_GROUP: torch.zeros(1, obs_dim)}, batch_size=[1])
    groups = {"actor": [OBS_GROUP], "critic": [OBS_GROUP]}
    return MLPModel(template, groups, "actor", act_dim, **cfg)


class TrainedResidual:
    """The deterministic residual of a trained actor (batched numpy in, numpy out)."""

    def __init__(
        self,
        actor_state: Mapping[str, torch.Tensor],
        network: Mapping[str, Any],
        obs_dim: int,
        act_dim: int,
        meta: Mapping[str, Any] | None = None,
    ):
        self.obs_dim, self.act_dim = int(obs_dim), int(act_dim)
        self.network = {k: network[k] for k in NETWORK_KEYS}
        self.meta = dict(meta or {})
        self.model = _network(self.network, self.obs_dim, self.act_dim)
        self.model.load_state_dict(dict(actor_state), strict=True)
        self.model.eval()

    def act(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float32)
        if obs.ndim != 2 or obs.shape[1] != self.obs_dim:
            raise ValueError(
                f"residual expects observations of shape (N, {self.obs_dim}), got {obs.shape}"
            )
        with torch.inference_mode():
            td = TensorDict({OBS_GROUP: torch.from_numpy(obs)}, batch_size=[obs.shape[0]])
            u = self.model(td).clamp(-1.0, 1.0)
        return u.numpy().astype(np.float32, copy=True)


def save_residual(
    out_dir: Path,
    actor_state: Mapping[str, torch.Tensor],
    params: PPOParams,
    obs_dim: int,
    act_dim: int,
    meta: Mapping[str, Any] | None = None,
) -> None:
    """Writes ``residual.pt`` and ``residual.json`` under ``out_dir``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    network = {k: getattr(params, k) for k in NETWORK_KEYS}
    network["hidden_dims"] = list(network["hidden_dims"])
    torch.save(
        {k: v.detach().cpu().contiguous() for k, v in actor_state.items()}, out_dir / MODEL_FILE
    )
    config = {
        "format": FORMAT,
        "obs_dim": int(obs_dim),
        "act_dim": int(act_dim),
        "network": network,
        "meta": dict(meta or {}),
    }
    (out_dir / CONFIG_FILE).write_text(json.dumps(config, indent=2, sort_keys=True) + "\n")


def load_residual(path: Path) -> TrainedResidual:
    """The residual stored in directory ``path``.

    Raises:
        ResidualCheckpointError: a file is missing or unreadable, the config is not a residual
            config, or the weights do not fit the network it describes.
    """
    path = Path(path)
    cfg_path, model_path = path / CONFIG_FILE, path / MODEL_FILE
    for f in (cfg_path, model_path):
        if not f.is_file():
            raise ResidualCheckpointError(f"residual {path}: missing {f.name}")
    try:
        cfg = json.loads(cfg_path.read_text())
        if cfg.get("format") != FORMAT:
            raise ValueError(f"format {cfg.get('format')!r}, expected {FORMAT!r}")
        network = {k: cfg["network"][k] for k in NETWORK_KEYS}
        obs_dim, act_dim = int(cfg["obs_dim"]), int(cfg["act_dim"])
    except (ValueError, KeyError, TypeError, AttributeError) as exc:
        raise ResidualCheckpointError(
            f"residual {cfg_path}: not a residual config ({exc})"
        ) from None
    try:
        state = torch.load(model_path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for a damaged file
        first = (str(exc).splitlines() or [type(exc).__name__])[0]
        raise ResidualCheckpointError(f"residual {model_path}: unreadable ({first})") from None
    if not isinstance(state, dict):
        raise ResidualCheckpointError(f"residual {model_path}: not a state dict")
    try:
        return TrainedResidual(state, network, obs_dim, act_dim, cfg.get("meta"))
    except (RuntimeError, ValueError, TypeError) as exc:
        first = (str(exc).splitlines() or [type(exc).__name__])[0].strip()
        detail = " ".join(str(exc).split())[:300]
        raise ResidualCheckpointError(
            f"residual {model_path}: the weights do not fit {cfg_path.name}'s network "
            f"(obs_dim {obs_dim}, act_dim {act_dim}, hidden {network['hidden_dims']}): "
            f"{detail or first}"
        ) from None
