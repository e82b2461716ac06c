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
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import torch
from torch import nn

from stages.policies import dexmove_features, flow
from stages.policies.base import PolicyModel, as_tensor_dict, seeded
from stages.policies.common import (
    check_batch,
    require,
    require_choice,
    shift_history,
)
from stages.policies.layers import TimeEmbedding, transformer_encoder
from stages.policies.normalize import Normalizer

__all__ = ["CONDITION_KEYS", "WRIST_ROTATIONS", "DexMoveAction", "DexMoveConfig", "DexMovePolicy"]

WRIST_ROTATIONS = ("euler", "world")
"""How generated wrist rotations are offset from the last state (``wrist_rotation``)."""

CONDITION_KEYS = ("joints", "wrist", "object_pose", "contacts", "forces", "goal", "desired_forces")
TARGET_KEYS = ("future_joints", "future_wrist")


@dataclass(frozen=True)
class DexMoveConfig:
    """DexMove-Policy hyperparameters.

    Attributes:
        n_joints: finger joints of the hand (16 or 22 for the hands in assets/).
        n_fingers: fingers with a contact flag and a force.
        history: H, history frames.
        future: Tf, frames per action chunk.
        d_model: token width.
        n_heads: attention heads (divides ``d_model``).
        encoder_layers: layers of the condition encoder.
        decoder_layers: layers of the velocity decoder.
        ff_mult: feed-forward width as a multiple of ``d_model``.
        use_desired_forces: condition on TaFo-Net's desired forces.
        sampler_steps: default K of the ODE sampler.
        sampler: ``"euler"`` or ``"heun"``.
        time_sampling: flow-time distribution in training, one of ``flow.TIME_SAMPLINGS``.
        dropout: dropout probability in the transformer layers.
        init_seed: seed of the parameter initialization.
        object_frame: express poses and the generated wrist states in the current object frame.
        wrist_rotation: how a generated wrist state's rotation is offset from the last one:
            ``"euler"``, as differences of its x-y-z hinge angles (in the object frame with
            ``object_frame``), or ``"world"`` (needs ``object_frame``), as the rotation vector
            of the turn that carries the last orientation to it, in the object frame's axes
            (its z part is the turn about the vertical, its x and y parts tilt the hand).
            Hinge-angle differences couple: a pure turn about the vertical of a tilted hand
            changes all three, so their errors tilt the hand; the rotation vector keeps a
            vertical turn in one coordinate.
        hand_history: condition on the hand-state history; false: every history token holds
            the current hand state (object poses, contacts and forces keep their history), so
            the policy cannot just extrapolate the hand's own motion.
        wrist_origin: world position of the wrist at zero wrist action [m] (the scene's
            ``hand_pos``; needed to turn wrist slides into the object frame).
        history_noise: training only: the history's finger joints shifted by
            :func:`~stages.policies.common.shift_history` with this std [rad]; the targets are
            offsets from the shifted last state, so they include the way back (0: off).
    """

    n_joints: int = 22
    n_fingers: int = 5
    history: int = 8
    future: int = 8
    d_model: int = 64
    n_heads: int = 4
    encoder_layers: int = 2
    decoder_layers: int = 2
    ff_mult: int = 2
    use_desired_forces: bool = True
    sampler_steps: int = 10
    sampler: str = "euler"
    time_sampling: str = "uniform"
    dropout: float = 0.0
    init_seed: int = 0
    object_frame: bool = True
    wrist_rotation: str = "euler"
    hand_history: bool = True
    wrist_origin: tuple[float, float, float] = (0.0, 0.0, 0.0)
    history_noise: float = 0.0

    def __post_init__(self) -> None:
        for key in (
            "n_joints",
            "n_fingers",
            "history",
            "future",
            "d_model",
            "n_heads",
            "encoder_layers",
            "decoder_layers",
            "ff_mult",
            "sampler_steps",
        ):
            v = getattr(self, key)
            require(isinstance(v, int) and v >= 1, f"DexMoveConfig.{key}", v, "an int >= 1")
        require(
            self.d_model % self.n_heads == 0,
            "DexMoveConfig.d_model",
            self.d_model,
            f"a multiple of n_heads={self.n_heads}",
        )
        require_choice("DexMoveConfig.sampler", self.sampler, flow.SAMPLERS)
        require_choice("DexMoveConfig.time_sampling", self.time_sampling, flow.TIME_SAMPLINGS)
        require(0.0 <= self.dropout < 1.0, "DexMoveConfig.dropout", self.dropout, "in [0, 1)")
        require(
            isinstance(self.use_desired_forces, bool),
            "DexMoveConfig.use_desired_forces",
            self.use_desired_forces,
            "true or false",
        )
        require(
            isinstance(self.object_frame, bool),
            "DexMoveConfig.object_frame",
            self.object_frame,
            "true or false",
        )
        require_choice("DexMoveConfig.wrist_rotation", self.wrist_rotation, WRIST_ROTATIONS)
        require(
            self.object_frame or self.wrist_rotation == "euler",
            "DexMoveConfig.wrist_rotation",
            self.wrist_rotation,
            "'euler' without object_frame",
        )
        require(self.history_noise >= 0, "DexMoveConfig.history_noise", self.history_noise, ">= 0")
        require(
            len(self.wrist_origin) == 3,
            "DexMoveConfig.wrist_origin",
            self.wrist_origin,
            "three coordinates [m]",
        )

    @property
    def state_dim(self) -> int:
        """Hand-state width: finger joints + wrist pose (6)."""
        return self.n_joints + 6

    @property
    def history_feature_dim(self) -> int:
        """Width of one history token's raw features."""
        wrist = 9 if self.object_frame else 6  # position + 6D rotation, or the joint values
        return self.n_joints + wrist + 2 + 2 + 7 + 2 * self.n_fingers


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
