"""Generic conditional flow matching (rectified-flow path) and its ODE sampler.

The probability path is the straight line from noise ``X_0 ~ N(0, I)`` to data ``X_1``::

    X_t = (1 - t) X_0 + t X_1,       target velocity  X_1 - X_0,
    loss = E_{t, X_0} || (X_1 - X_0) - u(X_t, t, cond) ||^2.

A model supplies ``u`` as a closure ``velocity(x_t, t)`` that has its condition baked in (so the
condition can be encoded once and reused by every sampler step). Sampling integrates
``dx/dt = u(x, t)`` from ``t = 0`` to ``t = 1`` in ``K`` steps with Euler (K velocity evaluations)
or Heun (2K evaluations, second order).
"""

from __future__ import annotations

from collections.abc import Callable

import torch

from stages.policies.common import require, require_choice

__all__ = [
    "SAMPLERS",
    "TIME_SAMPLINGS",
    "VelocityFn",
    "flow_matching_loss",
    "interpolate",
    "sample_flow",
    "sample_times",
]

VelocityFn = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]
"""``velocity(x_t (B, ...), t (B,)) -> u (B, ...)``."""

SAMPLERS = ("euler", "heun")
TIME_SAMPLINGS = ("uniform", "logit_normal")


def interpolate(x0: torch.Tensor, x1: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """The point ``(1 - t) x0 + t x1`` of the straight path.

    Args:
        x0: noise.  # (B, ...)
        x1: data.  # (B, ...)
        t: flow times in [0, 1].  # (B,)
    """
    tb = t.reshape(t.shape[0], *([1] * (x1.dim() - 1)))
    return (1.0 - tb) * x0 + tb * x1


def sample_times(
    n: int, generator: torch.Generator | None = None, kind: str = "uniform"
) -> torch.Tensor:
    """Training flow times in [0, 1]: uniform, or logit-normal (more weight mid-path).  # (n,)"""
    require_choice("time_sampling", kind, TIME_SAMPLINGS)
    if kind == "uniform":
        return torch.rand(n, generator=generator)
    return torch.sigmoid(torch.randn(n, generator=generator))


def flow_matching_loss(
    velocity: VelocityFn,
    x1: torch.Tensor,
    generator: torch.Generator | None = None,
    time_sampling: str = "uniform",
) -> torch.Tensor:
    """Conditional flow-matching loss of one batch (mean squared velocity error).

    Args:
        velocity: the model's velocity field, condition baked in.
        x1: data samples (already normalized).  # (B, ...)
        generator: source of the noise and the flow times (the trainer passes a seeded one).
        time_sampling: one of :data:`TIME_SAMPLINGS`.

    Returns:
        Scalar loss, averaged over every element.
    """
    x0 = torch.randn(x1.shape, generator=generator, dtype=x1.dtype)
    t = sample_times(x1.shape[0], generator, time_sampling).to(x1.dtype)
    u = velocity(interpolate(x0, x1, t), t)
    return torch.mean((u - (x1 - x0)) ** 2)


@torch.no_grad()
def sample_flow(
    velocity: VelocityFn, x0: torch.Tensor, steps: int, method: str = "euler"
) -> torch.Tensor:
    """Integrate the flow ODE from ``t = 0`` (noise ``x0``) to ``t = 1`` in ``steps`` steps.

    Args:
        velocity: the model's velocity field, condition baked in.
        x0: initial noise.  # (B, ...)
        steps: number K of integration steps (>= 1).
        method: ``"euler"`` (K evaluations) or ``"heun"`` (2K evaluations).

    Returns:
        Samples at ``t = 1``.  # (B, ...)
    """
    require(isinstance(steps, int) and steps >= 1, "steps", steps, "an int >= 1")
    require_choice("method", method, SAMPLERS)
    x = x0
    dt = 1.0 / steps
    for k in range(steps):
        t = torch.full((x.shape[0],), k * dt, dtype=x.dtype)
        v = velocity(x, t)
        if method == "euler":
            x = x + dt * v
        else:
            x_pred = x + dt * v
            v_next = velocity(x_pred, t + dt)
            x = x + 0.5 * dt * (v + v_next)
    return x
