"""Small building blocks shared by the policy networks."""

from __future__ import annotations

import math

import torch
from torch import nn

__all__ = [
    "FourierEmbedding",
    "TimeEmbedding",
    "causal_mask",
    "encoder_layer",
    "mlp",
    "transformer_encoder",
]


def mlp(sizes: list[int], activation: type[nn.Module] = nn.GELU) -> nn.Sequential:
    """Linear layers of the given sizes with ``activation`` between them (none after the last)."""
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2:
            layers.append(activation())
    return nn.Sequential(*layers)


def encoder_layer(d_model: int, n_heads: int, ff_mult: int, dropout: float) -> nn.Module:
    """One pre-norm transformer encoder layer (batch first)."""
    return nn.TransformerEncoderLayer(
        d_model,
        n_heads,
        ff_mult * d_model,
        dropout,
        activation="gelu",
        batch_first=True,
        norm_first=True,
    )


def transformer_encoder(
    d_model: int, n_heads: int, n_layers: int, ff_mult: int, dropout: float
) -> nn.TransformerEncoder:
    """A stack of :func:`encoder_layer` with a final LayerNorm."""
    return nn.TransformerEncoder(
        encoder_layer(d_model, n_heads, ff_mult, dropout),
        n_layers,
        norm=nn.LayerNorm(d_model),
        enable_nested_tensor=False,
    )


def causal_mask(n: int) -> torch.Tensor:
    """Boolean attention mask where query i may attend only keys j <= i (True = blocked).

    Returns:
        Mask for ``nn.MultiheadAttention``.  # (n, n)
    """
    return torch.triu(torch.ones(n, n, dtype=torch.bool), diagonal=1)


class FourierEmbedding(nn.Module):
    """Geometric embedding of low-dimensional positions: sin/cos at octave frequencies + Linear.

    Args:
        in_dim: position dimension (2 for pad-frame marker positions).
        out_dim: embedding width.
        n_freqs: number of octaves; frequency k is ``2^k * pi`` per unit of ``scale``.
        scale: length that maps to 1 [same unit as the positions], e.g. the pad radius [m].
    """

    freqs: torch.Tensor

    def __init__(self, in_dim: int, out_dim: int, n_freqs: int, scale: float) -> None:
        super().__init__()
        self.scale = float(scale)
        self.register_buffer("freqs", math.pi * 2.0 ** torch.arange(n_freqs), persistent=False)
        self.proj = nn.Linear(in_dim * (2 * n_freqs + 1), out_dim)

    def forward(self, pos: torch.Tensor) -> torch.Tensor:
        """Embed ``pos`` (..., in_dim) -> (..., out_dim)."""
        p = pos / self.scale
        ang = p[..., None] * self.freqs  # (..., in_dim, n_freqs)
        feats = torch.cat([p, torch.sin(ang).flatten(-2), torch.cos(ang).flatten(-2)], dim=-1)
        return self.proj(feats)


class TimeEmbedding(nn.Module):
    """Embedding of the flow time t in [0, 1]: sinusoidal features followed by a small MLP."""

    freqs: torch.Tensor

    def __init__(self, dim: int, n_freqs: int = 16, max_period: float = 1000.0) -> None:
        super().__init__()
        freqs = torch.exp(-math.log(max_period) * torch.arange(n_freqs) / n_freqs)
        self.register_buffer("freqs", freqs * 1000.0, persistent=False)
        self.net = mlp([2 * n_freqs, dim, dim])

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        """Embed flow times (B,) -> (B, dim)."""
        ang = t[:, None] * self.freqs
        return self.net(torch.cat([torch.sin(ang), torch.cos(ang)], dim=-1))
