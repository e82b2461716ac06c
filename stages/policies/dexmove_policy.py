"""DexMove-Policy: conditional flow matching over the next Tf frames of hand states.

The generated quantity is the chunk of future hand states ``s = (q, wrist)`` (finger joints
[rad], wrist x, y, z [m], roll, pitch, yaw [rad]) as offsets from the last history state,
normalized per (future frame, feature). With ``object_frame`` (the default) every pose-like
quantity, inputs and generated wrist states alike, lives in the current object frame
(:mod:`~stages.policies.frames`: origin at the object's position at the last history frame,
x along its yaw), so the policy is exactly invariant to where the task is on the table and to
turning the scene about the vertical; without it only the planar positions are taken relative
to the current object position (world axes). The condition is

- the state history, one token per frame: joints, wrist pose (object frame: position and a
  6D rotation encoding), object pose, the causal SE(2) object/goal features, contact flags and
  finger forces;
- a goal token (target pose relative to the current object pose, object frame);
- Tf desired-force tokens (TaFo-Net's forecast G_{1:Tf}; the ground truth during training),
  dropped with ``use_desired_forces=False``.

A transformer encoder fuses the condition tokens once; a transformer decoder over the Tf noisy
state tokens (plus the flow-time embedding) cross-attends to them and outputs the velocity. The
sampler integrates K steps reusing the encoded condition, so one action chunk costs one encoder
pass and K (Euler) or 2K (Heun) decoder passes.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import NamedTuple

import numpy as np
import torch
from torch import nn

from stages.policies import dexmove_features, flow
from stages.policies.base import PolicyModel, as_tensor_dict, seeded
from stages.policies.common import (
    check_batch,
    require,
    shift_history,
)
from stages.policies.dexmove_config import DexMoveConfig
from stages.policies.layers import TimeEmbedding, transformer_encoder
from stages.policies.normalize import Normalizer
from stages.policies.settings import WRIST_ROTATIONS

__all__ = ["CONDITION_KEYS", "WRIST_ROTATIONS", "DexMoveAction", "DexMoveConfig", "DexMovePolicy"]

CONDITION_KEYS = ("joints", "wrist", "object_pose", "contacts", "forces", "goal", "desired_forces")
TARGET_KEYS = ("future_joints", "future_wrist")


class DexMoveAction(NamedTuple):
    """One sampled action chunk in physical units."""

    joints: torch.Tensor  # (B, Tf, n_joints) finger joint targets [rad]
    wrist: torch.Tensor  # (B, Tf, 6) wrist x, y, z [m], roll, pitch, yaw [rad]


class DexMovePolicy(PolicyModel):
    """Flow-matching trajectory policy; see the module docstring."""

    kind = "dexmove"
    config_cls = DexMoveConfig

    def __init__(self, config: DexMoveConfig) -> None:
        super().__init__()
        require(isinstance(config, DexMoveConfig), "config", type(config), "a DexMoveConfig")
        self.config = c = config
        d = c.d_model
        with seeded(c.init_seed):
            self.history_norm = Normalizer((c.history_feature_dim,), "history_features")
            self.goal_norm = Normalizer((4,), "goal_features")
            self.force_norm = Normalizer((c.n_fingers,), "desired_forces")
            # offsets that never vary (a turn-free wrist's tilt) stay constant: their float32
            # rounding noise (~1e-7) must not be normalized up to unit scale
            self.offset_norm = Normalizer((c.future, c.state_dim), "future_offsets", min_std=1e-5)
            self.history_in = nn.Linear(c.history_feature_dim, d)
            self.goal_in = nn.Linear(4, d)
            self.force_in = nn.Linear(c.n_fingers, d)
            n_tokens = c.history + 1 + (c.future if c.use_desired_forces else 0)
            self.cond_pos = nn.Parameter(0.02 * torch.randn(n_tokens, d))
            self.encoder = transformer_encoder(d, c.n_heads, c.encoder_layers, c.ff_mult, c.dropout)
            self.state_in = nn.Linear(c.state_dim, d)
            self.future_pos = nn.Parameter(0.02 * torch.randn(c.future, d))
            self.time_emb = TimeEmbedding(d)
            layer = nn.TransformerDecoderLayer(
                d,
                c.n_heads,
                c.ff_mult * d,
                c.dropout,
                activation="gelu",
                batch_first=True,
                norm_first=True,
            )
            self.decoder = nn.TransformerDecoder(layer, c.decoder_layers, norm=nn.LayerNorm(d))
            self.velocity_out = nn.Linear(d, c.state_dim)
            nn.init.zeros_(self.velocity_out.weight)
            nn.init.zeros_(self.velocity_out.bias)

    def batch_spec(self) -> dict[str, tuple[int, ...]]:
        c = self.config
        h, tf, f = c.history, c.future, c.n_fingers
        return {
            "joints": (h, c.n_joints),
            "wrist": (h, 6),
            "object_pose": (h, 3),
            "contacts": (h, f),
            "forces": (h, f),
            "goal": (3,),
            "desired_forces": (tf, f),
            "future_joints": (tf, c.n_joints),
            "future_wrist": (tf, 6),
        }

    def _features(
        self, batch: Mapping[str, torch.Tensor]
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Raw history features (B, H, Dh), goal features (B, 4) and last state (B, Ds)."""
        return dexmove_features.condition_features(self.config, batch)

    def _targets(self, batch: Mapping[str, torch.Tensor], last: torch.Tensor) -> torch.Tensor:
        """The generated quantity of a batch: future offsets from ``last``.  # (B, Tf, Ds)"""
        return dexmove_features.future_offsets(self.config, batch, last)

    def fit_normalization(self, arrays: Mapping[str, np.ndarray]) -> None:
        """Fit history, goal, desired-force and future-offset statistics from training arrays."""
        spec = self.batch_spec()
        t = as_tensor_dict(arrays, tuple(spec))
        check_batch(t, spec, self.kind)
        hist, goal, last = self._features(t)
        c = self.config
        contacts_start = c.history_feature_dim - 2 * c.n_fingers
        self.history_norm.fit(hist, identity=range(contacts_start, contacts_start + c.n_fingers))
        self.goal_norm.fit(goal)
        self.force_norm.fit(t["desired_forces"])
        self.offset_norm.fit(self._targets(t, last))

    def encode(self, batch: Mapping[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """Encoded condition tokens (B, S, D) and the last history state (B, Ds)."""
        self.check_batch(batch, CONDITION_KEYS)
        hist, goal, last = self._features(batch)
        tokens = [
            self.history_in(self.history_norm.normalize(hist)),
            self.goal_in(self.goal_norm.normalize(goal))[:, None],
        ]
        if self.config.use_desired_forces:
            tokens.append(self.force_in(self.force_norm.normalize(batch["desired_forces"])))
        return self.encoder(torch.cat(tokens, dim=1) + self.cond_pos), last

    def velocity(self, x: torch.Tensor, t: torch.Tensor, memory: torch.Tensor) -> torch.Tensor:
        """Flow velocity of normalized offsets ``x`` (B, Tf, Ds) at times ``t`` (B,)."""
        h = self.state_in(x) + self.future_pos + self.time_emb(t)[:, None]
        return self.velocity_out(self.decoder(h, memory))

    def loss(
        self, batch: Mapping[str, torch.Tensor], generator: torch.Generator | None = None
    ) -> torch.Tensor:
        """Flow-matching loss of a batch keyed as :meth:`batch_spec`."""
        self.check_batch(batch, tuple(self.batch_spec()))
        if self.config.history_noise > 0:
            joints = shift_history(batch["joints"], self.config.history_noise, generator)
            batch = {**batch, "joints": joints}
        memory, last = self.encode(batch)
        x1 = self.offset_norm.normalize(self._targets(batch, last))
        return flow.flow_matching_loss(
            lambda x, t: self.velocity(x, t, memory), x1, generator, self.config.time_sampling
        )

    @torch.no_grad()
    def sample(
        self,
        batch: Mapping[str, torch.Tensor],
        steps: int | None = None,
        method: str | None = None,
        generator: torch.Generator | None = None,
        temperature: float = 1.0,
    ) -> DexMoveAction:
        """Sample the next action chunk.

        Args:
            batch: the condition keys (:data:`CONDITION_KEYS`) as in :meth:`batch_spec`.
            steps: sampler steps K (default ``config.sampler_steps``).
            method: ``"euler"`` or ``"heun"`` (default ``config.sampler``).
            generator: source of the initial noise.
            temperature: scale of the initial noise (0: the flow's deterministic mode-seeking
                sample from the mean of the prior).

        Returns:
            Future finger joints and wrist poses, Tf frames.
        """
        c = self.config
        memory, last = self.encode(batch)
        require(temperature >= 0.0, "temperature", temperature, "a value >= 0")
        x0 = temperature * torch.randn((last.shape[0], c.future, c.state_dim), generator=generator)
        x1 = flow.sample_flow(
            lambda x, t: self.velocity(x, t, memory),
            x0,
            steps or c.sampler_steps,
            method or c.sampler,
        )
        offsets = self.offset_norm.denormalize(x1)
        return DexMoveAction(*dexmove_features.future_states(c, batch, offsets, last))
