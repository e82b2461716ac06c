"""Shared plumbing of the policy networks: errors, strict config dicts, batch checks, pose features.

Everything here is torch/numpy plus :mod:`pipeline.schema` (the validator every config class
shares), so that the train and evaluate stages (and tests) can use the networks without the
rest of the pipeline.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, TypeVar

import torch

from pipeline import schema
from stages.policies.errors import BatchError, PolicyConfigError, PolicyError

__all__ = [
    "BatchError",
    "PolicyConfigError",
    "PolicyError",
    "check_batch",
    "config_from_dict",
    "config_to_dict",
    "require",
    "require_choice",
    "se2_pose_features",
    "shift_history",
    "wrap_angle",
]

C = TypeVar("C")


def require(ok: bool, name: str, value: Any, valid: str) -> None:
    """Raise :class:`PolicyConfigError` naming ``name`` unless ``ok``.

    Args:
        ok: the condition that must hold.
        name: config key, e.g. ``"TaFoNetConfig.d_model"``.
        value: the offending value.
        valid: what is valid, e.g. ``"a positive multiple of n_heads"``.
    """
    if not ok:
        raise PolicyConfigError(f"{name}={value!r} is invalid; expected {valid}")


def require_choice(name: str, value: Any, choices: tuple[Any, ...]) -> None:
    """Raise :class:`PolicyConfigError` unless ``value`` is one of ``choices``."""
    require(value in choices, name, value, f"one of {list(choices)}")


def config_to_dict(config: Any) -> dict[str, Any]:
    """A config dataclass as a JSON-ready dict (tuples become lists)."""
    return schema.config_to_dict(config)


def config_from_dict(cls: type[C], data: Mapping[str, Any]) -> C:
    """Build config class ``cls`` from a dict (a checkpoint's JSON) with the one validator of
    every config (:func:`pipeline.schema.build_config`): unknown keys are refused, lists become
    tuples, so a JSON round trip is exact.

    Raises:
        PolicyConfigError: naming the key and what is valid.
    """
    return schema.build_config(cls, data, cls.__name__, error=PolicyConfigError)


def check_batch(
    batch: Mapping[str, torch.Tensor],
    spec: Mapping[str, tuple[int, ...]],
    what: str,
    required: tuple[str, ...] | None = None,
) -> int:
    """Check that ``batch`` holds float tensors of the shapes in ``spec``; return the batch size.

    Args:
        batch: name -> tensor of shape ``(B, *spec[name])``.
        spec: name -> per-sample shape.
        what: the model's name, for messages.
        required: keys that must be present (default: every key of ``spec``); keys of ``spec``
            that are present are checked too.

    Raises:
        BatchError: naming the key, the shape found and the shape expected.
    """
    keys = tuple(spec) if required is None else required
    missing = [k for k in keys if k not in batch]
    if missing:
        raise BatchError(f"{what} batch lacks key(s) {missing}; it needs {list(keys)}")
    size = None
    for key, shape in spec.items():
        if key not in batch:
            continue
        x = batch[key]
        if not isinstance(x, torch.Tensor) or not x.is_floating_point():
            raise BatchError(f"{what} batch[{key!r}] must be a float tensor, got {type(x)}")
        if tuple(x.shape[1:]) != tuple(shape) or (size is not None and x.shape[0] != size):
            want = ("B", *shape) if size is None else (size, *shape)
            raise BatchError(f"{what} batch[{key!r}] has shape {tuple(x.shape)}; expected {want}")
        size = x.shape[0]
    assert size is not None
    return size


def wrap_angle(a: torch.Tensor) -> torch.Tensor:
    """Angles wrapped into [-pi, pi) [rad]."""
    return torch.remainder(a + math.pi, 2.0 * math.pi) - math.pi


def se2_pose_features(pose: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
    """Causal, SE(2)-invariant per-frame features of a planar object trajectory and its goal.

    For frame i: the object's motion since frame i-1 and the goal relative to the object at
    frame i, both expressed in the object frame at i. Frame 0 has zero motion. Only frames <= i
    enter frame i's features, so a causal model stays causal.

    Args:
        pose: object poses (x, y [m], yaw [rad]).  # (B, T, 3)
        goal: goal pose (x, y [m], yaw [rad]).  # (B, 3)

    Returns:
        (dx, dy [m], dyaw [rad], goal_dx, goal_dy [m], sin, cos of goal yaw offset).  # (B, T, 7)
    """
    prev = torch.cat([pose[:, :1], pose[:, :-1]], dim=1)
    c, s = torch.cos(pose[..., 2]), torch.sin(pose[..., 2])

    def to_object_frame(dxy: torch.Tensor) -> torch.Tensor:
        return torch.stack(
            [c * dxy[..., 0] + s * dxy[..., 1], -s * dxy[..., 0] + c * dxy[..., 1]], dim=-1
        )

    motion = to_object_frame(pose[..., :2] - prev[..., :2])
    dyaw = wrap_angle(pose[..., 2] - prev[..., 2])
    goal_xy = to_object_frame(goal[:, None, :2] - pose[..., :2])
    goal_yaw = goal[:, None, 2] - pose[..., 2]
    return torch.cat(
        [
            motion,
            dyaw[..., None],
            goal_xy,
            torch.sin(goal_yaw)[..., None],
            torch.cos(goal_yaw)[..., None],
        ],
        dim=-1,
    )


def shift_history(
    x: torch.Tensor, std: float, generator: torch.Generator | None = None
) -> torch.Tensor:
    """``x`` (B, H, D) shifted by one N(0, ``std``) offset per window and feature (the same at
    every frame: a drifted state, not jitter) plus N(0, ``std`` / 5) per frame (DART-style
    noise: a policy trained on it, with its targets relative to the shifted state, learns to
    steer back from its own drift).  # (B, H, D)"""
    offset = torch.randn((x.shape[0], 1, x.shape[2]), generator=generator, dtype=x.dtype)
    jitter = torch.randn(x.shape, generator=generator, dtype=x.dtype)
    return x + std * offset + (std / 5.0) * jitter
