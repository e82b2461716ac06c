"""TaFo-Net: a tactile force planner that forecasts future tactile fields and finger forces.

Architecture, for a history of T frames of the five pads' tactile fields:

1. **spatial** - per finger and frame, a light transformer (width ``spatial_dim``) over the
   pad's markers; each marker token is a linear map of its channels plus a geometric (Fourier)
   embedding of its pad-frame position; mean-pooled and projected into one finger token;
2. the finger token gets a finger-identity embedding, a temporal position embedding and an
   embedding of the causal SE(2) object/goal features of its frame
   (:func:`~stages.policies.common.se2_pose_features`);
3. ``fusion_layers`` times: **cross-finger** self-attention over the five finger tokens of one
   frame (switched off by ``cross_finger=False``), then **causal temporal** self-attention per
   finger (the token of frame i sees frames <= i only);
4. heads: from the token of frame i, the desired finger forces at frames i+1..i+Tf and the
   tactile fields of those frames (reconstruction target; contact flags as logits).

Training uses every history position (teacher forcing, as in a causal language model): a training
window holds ``H + Tf`` frames and position i is supervised with frames i+1..i+Tf. At inference
:meth:`TaFoNet.predict` returns the forecast of the last history frame. With
``use_shear=False`` the two shear channels are dropped from the input and the reconstruction
target (the "without shear" ablation); the input contract stays four channels.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from pipeline.schema import param
from stages.policies.base import PolicyModel, as_tensor_dict, seeded
from stages.policies.common import (
    BatchError,
    PolicyConfigError,
    check_batch,
    require,
    se2_pose_features,
)
from stages.policies.layers import FourierEmbedding, causal_mask, encoder_layer, transformer_encoder
from stages.policies.normalize import Normalizer
from stages.policies.settings import TaFoNetSettings

__all__ = [
    "TACTILE_CHANNELS",
    "TaFoLoss",
    "TaFoNet",
    "TaFoNetConfig",
    "TaFoOutput",
    "TaFoPrediction",
]

TACTILE_CHANNELS = ("depth", "shear_x", "shear_y", "contact")
"""Per-marker channels: penetration depth [m] (>= 0), 2-D pad-frame shear [m], contact {0, 1}."""
_DEPTH, _CONTACT = 0, 3
_N_POSE_FEATURES = 7


@dataclass(frozen=True)
class TaFoNetConfig(TaFoNetSettings, section="TaFoNetConfig", error=PolicyConfigError):
    """TaFo-Net hyperparameters: the train stage's settings (:class:`TaFoNetSettings`) and what
    the stage fills in."""

    n_fingers: int = param(5, "Tactile pads (finger tokens per frame).", range=(1, None))
    n_markers: int = param(33, "Markers per pad.", range=(1, None))
    history: int = param(8, "H, the most history frames the model takes.", range=(1, None))
    future: int = param(8, "Tf, forecast horizon [frames].", range=(1, None))
    ff_mult: int = param(2, "Feed-forward width as a multiple of d_model.", range=(1, None))
    n_pos_freqs: int = param(
        4, "Octaves of the geometric marker-position embedding.", range=(1, None)
    )
    cross_finger: bool = param(
        True,
        "Cross-finger attention (false: the 'without cross-finger' ablation, each finger's "
        "output depends on its own pad only).",
    )
    use_shear: bool = param(
        True, "Feed the two shear channels (false: the 'without shear' ablation)."
    )
    dropout: float = param(
        0.0, "Dropout probability in the transformer layers, below 1.", range=(0.0, 1.0)
    )
    tactile_weight: float = param(
        1.0, "Weight of the tactile-field reconstruction loss.", range=(0.0, None)
    )
    force_weight: float = param(1.0, "Weight of the finger-force loss.", range=(0.0, None))
    init_seed: int = param(0, "Seed of the parameter initialization.", range=(0, None))

    def check(self) -> None:
        super().check()
        require(self.dropout < 1.0, "TaFoNetConfig.dropout", self.dropout, "in [0, 1)")

    @property
    def channels(self) -> tuple[int, ...]:
        """Indices into :data:`TACTILE_CHANNELS` the model uses."""
        return (0, 1, 2, 3) if self.use_shear else (_DEPTH, _CONTACT)


class TaFoOutput(NamedTuple):
    """Forecasts of every history position, in normalized units (contact as logits)."""

    forces: torch.Tensor  # (B, T, Tf, F)
    tactile: torch.Tensor  # (B, T, Tf, F, M, C) over config.channels


class TaFoPrediction(NamedTuple):
    """Forecast of the last history frame, in physical units."""

    forces: torch.Tensor  # (B, Tf, F) desired finger force proxy (penetration depth) [m], >= 0
    tactile: torch.Tensor  # (B, Tf, F, M, 4) fields; contact as probability; shear 0 if unused


class TaFoLoss(NamedTuple):
    """Loss terms of one batch (scalars)."""

    total: torch.Tensor
    tactile: torch.Tensor
    contact: torch.Tensor
    force: torch.Tensor


class TaFoNet(PolicyModel):
    """Tactile force planner; see the module docstring.

    Args:
        config: hyperparameters.
        marker_positions: marker positions on the pad, in the pad frame [m].  # (M, 2)
    """

    kind = "tafonet"
    config_cls = TaFoNetConfig
    marker_positions: torch.Tensor

    def __init__(
        self, config: TaFoNetConfig, marker_positions: np.ndarray | torch.Tensor | None = None
    ) -> None:
        super().__init__()
        require(isinstance(config, TaFoNetConfig), "config", type(config), "a TaFoNetConfig")
        if marker_positions is None:
            raise BatchError(f"TaFoNet needs marker_positions of shape ({config.n_markers}, 2)")
        pos = torch.as_tensor(np.asarray(marker_positions, dtype=np.float32))
        if tuple(pos.shape) != (config.n_markers, 2) or not torch.isfinite(pos).all():
            raise BatchError(
                f"marker_positions has shape {tuple(pos.shape)}; expected finite "
                f"({config.n_markers}, 2) pad-frame positions [m]"
            )
        scale = float(pos.norm(dim=-1).max())
        require(scale > 0.0, "marker_positions", "all at the origin", "distinct positions [m]")
        self.config = c = config
        self.register_buffer("marker_positions", pos)
        n_ch = len(c.channels)
        with seeded(c.init_seed):
            self.tactile_norm = Normalizer((n_ch,), "tactile")
            self.force_norm = Normalizer((c.n_fingers,), "forces")
            self.pose_norm = Normalizer((_N_POSE_FEATURES,), "pose_features")
            self.marker_in = nn.Linear(n_ch, c.spatial_dim)
            self.marker_pos = FourierEmbedding(2, c.spatial_dim, c.n_pos_freqs, scale)
            self.spatial = transformer_encoder(
                c.spatial_dim, c.spatial_heads, c.spatial_layers, c.ff_mult, c.dropout
            )
            self.spatial_out = nn.Linear(c.spatial_dim, c.d_model)
            self.finger_emb = nn.Parameter(0.02 * torch.randn(c.n_fingers, c.d_model))
            self.time_emb = nn.Parameter(0.02 * torch.randn(c.history, c.d_model))
            self.pose_in = nn.Linear(_N_POSE_FEATURES, c.d_model)
            self.cross = (
                nn.ModuleList(
                    encoder_layer(c.d_model, c.n_heads, c.ff_mult, c.dropout)
                    for _ in range(c.fusion_layers)
                )
                if c.cross_finger
                else None
            )
            self.temporal = nn.ModuleList(
                encoder_layer(c.d_model, c.n_heads, c.ff_mult, c.dropout)
                for _ in range(c.fusion_layers)
            )
            self.out_norm = nn.LayerNorm(c.d_model)
            self.force_head = nn.Linear(c.d_model, c.future)
            self.tactile_head = nn.Linear(c.d_model, c.future * c.n_markers * n_ch)

    @classmethod
    def from_state_dict(cls, config: TaFoNetConfig, state: Mapping[str, torch.Tensor]) -> TaFoNet:
        model = cls(config, state["marker_positions"])
        model.load_state_dict(state)
        return model

    def batch_spec(self) -> dict[str, tuple[int, ...]]:
        c = self.config
        window = c.history + c.future
        return {
            "tactile": (window, c.n_fingers, c.n_markers, len(TACTILE_CHANNELS)),
            "forces": (window, c.n_fingers),
            "object_pose": (c.history, 3),
            "goal": (3,),
        }

    def fit_normalization(self, arrays: Mapping[str, np.ndarray]) -> None:
        """Fit the tactile, force and pose-feature statistics from training windows."""
        t = as_tensor_dict(arrays, tuple(self.batch_spec()))
        check_batch(t, self.batch_spec(), self.kind)
        channels = list(self.config.channels)
        self.tactile_norm.fit(t["tactile"][..., channels], identity=[channels.index(_CONTACT)])
        self.force_norm.fit(t["forces"])
        feats = se2_pose_features(t["object_pose"], t["goal"])
        self.pose_norm.fit(feats, identity=[5, 6])

    def _check_inputs(self, tactile: torch.Tensor, pose: torch.Tensor, goal: torch.Tensor) -> None:
        c = self.config
        if tactile.dim() != 5 or not 1 <= tactile.shape[1] <= c.history:
            raise BatchError(
                f"tafonet tactile has shape {tuple(tactile.shape)}; expected (B, T, "
                f"{c.n_fingers}, {c.n_markers}, 4) with 1 <= T <= history={c.history}"
            )
        b, t = tactile.shape[:2]
        check_batch(
            {"tactile": tactile, "object_pose": pose, "goal": goal},
            {"tactile": (t, c.n_fingers, c.n_markers, 4), "object_pose": (t, 3), "goal": (3,)},
            self.kind,
        )

    def encode(
        self, tactile: torch.Tensor, object_pose: torch.Tensor, goal: torch.Tensor
    ) -> torch.Tensor:
        """Finger tokens after spatial, cross-finger and causal temporal attention.

        Args:
            tactile: raw tactile fields, channels as :data:`TACTILE_CHANNELS`.  # (B, T, F, M, 4)
            object_pose: object poses (x, y [m], yaw [rad]).  # (B, T, 3)
            goal: goal object pose (x, y [m], yaw [rad]).  # (B, 3)

        Returns:
            Tokens; the one of frame i depends on frames <= i only.  # (B, T, F, D)
        """
        self._check_inputs(tactile, object_pose, goal)
        c = self.config
        b, t, f, m, _ = tactile.shape
        d = c.d_model
        tac = self.tactile_norm.normalize(tactile[..., list(c.channels)])
        x = self.marker_in(tac) + self.marker_pos(self.marker_positions)  # (B, T, F, M, Ds)
        x = self.spatial(x.reshape(b * t * f, m, c.spatial_dim)).mean(dim=1)
        x = self.spatial_out(x).reshape(b, t, f, d)
        pose = self.pose_norm.normalize(se2_pose_features(object_pose, goal))  # (B, T, 7)
        x = x + self.finger_emb + self.pose_in(pose)[:, :, None] + self.time_emb[:t, None]
        mask = causal_mask(t)
        for i, temporal in enumerate(self.temporal):
            if self.cross is not None:
                x = self.cross[i](x.reshape(b * t, f, d)).reshape(b, t, f, d)
            x = x.transpose(1, 2).reshape(b * f, t, d)
            x = temporal(x, src_mask=mask)
            x = x.reshape(b, f, t, d).transpose(1, 2)
        return self.out_norm(x)

    def forward(
        self, tactile: torch.Tensor, object_pose: torch.Tensor, goal: torch.Tensor
    ) -> TaFoOutput:
        """Forecasts of every history position (normalized units); inputs as :meth:`encode`."""
        c = self.config
        h = self.encode(tactile, object_pose, goal)  # (B, T, F, D)
        b, t, f, _ = h.shape
        forces = self.force_head(h).permute(0, 1, 3, 2)  # (B, T, Tf, F)
        tac = self.tactile_head(h).reshape(b, t, f, c.future, c.n_markers, len(c.channels))
        return TaFoOutput(forces, tac.permute(0, 1, 3, 2, 4, 5))

    def loss_terms(self, batch: Mapping[str, torch.Tensor]) -> TaFoLoss:
        """Loss terms of a batch of ``H + Tf``-frame windows keyed as :meth:`batch_spec`."""
        c = self.config
        self.check_batch(batch, tuple(self.batch_spec()))
        h, tf = c.history, c.future
        out = self(batch["tactile"][:, :h], batch["object_pose"], batch["goal"])
        idx = torch.arange(h)[:, None] + torch.arange(1, tf + 1)[None]  # (H, Tf)
        channels = list(c.channels)
        target = self.tactile_norm.normalize(batch["tactile"][:, idx][..., channels])
        k = channels.index(_CONTACT)
        cont = [i for i in range(len(channels)) if i != k]
        tactile = F.mse_loss(out.tactile[..., cont], target[..., cont])
        contact = F.binary_cross_entropy_with_logits(out.tactile[..., k], target[..., k])
        force = F.mse_loss(out.forces, self.force_norm.normalize(batch["forces"][:, idx]))
        total = c.tactile_weight * (tactile + contact) + c.force_weight * force
        return TaFoLoss(total, tactile, contact, force)

    def loss(
        self, batch: Mapping[str, torch.Tensor], generator: torch.Generator | None = None
    ) -> torch.Tensor:
        """Total training loss (regression; ``generator`` is unused)."""
        return self.loss_terms(batch).total

    @torch.no_grad()
    def predict(
        self, tactile: torch.Tensor, object_pose: torch.Tensor, goal: torch.Tensor
    ) -> TaFoPrediction:
        """Desired future forces and tactile fields after the last history frame.

        Args:
            tactile: raw tactile history.  # (B, T, F, M, 4), T <= history
            object_pose: object pose history (x, y [m], yaw [rad]).  # (B, T, 3)
            goal: goal object pose.  # (B, 3)
        """
        c = self.config
        out = self(tactile, object_pose, goal)
        forces = self.force_norm.denormalize(out.forces[:, -1]).clamp_min(0.0)
        channels = list(c.channels)
        raw = self.tactile_norm.denormalize(out.tactile[:, -1])  # (B, Tf, F, M, C)
        k = channels.index(_CONTACT)
        raw[..., k] = torch.sigmoid(out.tactile[:, -1, ..., k])
        raw[..., channels.index(_DEPTH)] = raw[..., channels.index(_DEPTH)].clamp_min(0.0)
        tac = raw.new_zeros((*raw.shape[:-1], len(TACTILE_CHANNELS)))
        tac[..., channels] = raw
        return TaFoPrediction(forces, tac)
