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

from pipeline.schema import param
from stages.policies import flow, frames
from stages.policies.base import PolicyModel, as_tensor_dict, seeded
from stages.policies.common import (
    PolicyConfigError,
    check_batch,
    require,
    se2_pose_features,
    shift_history,
    wrap_angle,
)
from stages.policies.layers import TimeEmbedding, transformer_encoder
from stages.policies.normalize import Normalizer
from stages.policies.settings import WRIST_ROTATIONS, DexMoveSettings

__all__ = ["CONDITION_KEYS", "WRIST_ROTATIONS", "DexMoveAction", "DexMoveConfig", "DexMovePolicy"]

CONDITION_KEYS = ("joints", "wrist", "object_pose", "contacts", "forces", "goal", "desired_forces")
TARGET_KEYS = ("future_joints", "future_wrist")


@dataclass(frozen=True)
class DexMoveConfig(DexMoveSettings, section="DexMoveConfig", error=PolicyConfigError):
    """DexMove-Policy hyperparameters: the train stage's settings (:class:`DexMoveSettings`)
    and what the stage fills in."""

    n_joints: int = param(
        22, "Finger joints of the hand (16 or 22 for the hands in assets/).", range=(1, None)
    )
    n_fingers: int = param(5, "Fingers with a contact flag and a force.", range=(1, None))
    history: int = param(8, "H, history frames.", range=(1, None))
    future: int = param(8, "Tf, frames per action chunk.", range=(1, None))
    ff_mult: int = param(2, "Feed-forward width as a multiple of d_model.", range=(1, None))
    use_desired_forces: bool = param(True, "Condition on TaFo-Net's desired forces.")
    sampler: str = param("euler", "ODE sampler.", choices=flow.SAMPLERS)
    time_sampling: str = param(
        "uniform", "Flow-time distribution in training.", choices=flow.TIME_SAMPLINGS
    )
    dropout: float = param(
        0.0, "Dropout probability in the transformer layers, below 1.", range=(0.0, 1.0)
    )
    init_seed: int = param(0, "Seed of the parameter initialization.", range=(0, None))
    wrist_origin: tuple[float, float, float] = param(
        (0.0, 0.0, 0.0),
        "World position of the wrist at zero wrist action [m] (the scene's hand_pos; turns "
        "wrist slides into the object frame).",
    )

    def check(self) -> None:
        super().check()
        require(self.dropout < 1.0, "DexMoveConfig.dropout", self.dropout, "in [0, 1)")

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
        if not self.config.hand_history:
            batch = dict(batch)
            for key in ("joints", "wrist"):
                batch[key] = batch[key][:, -1:].expand_as(batch[key])
        if self.config.object_frame:
            return self._object_frame_features(batch)
        pose = batch["object_pose"]
        ref = pose[:, -1:, :2]  # current object position (B, 1, 2)
        wrist = batch["wrist"].clone()
        wrist[..., :2] = wrist[..., :2] - ref
        yaw = pose[..., 2]
        hist = torch.cat(
            [
                batch["joints"],
                wrist,
                pose[..., :2] - ref,
                torch.sin(yaw)[..., None],
                torch.cos(yaw)[..., None],
                se2_pose_features(pose, batch["goal"]),
                batch["contacts"],
                batch["forces"],
            ],
            dim=-1,
        )
        dgoal = batch["goal"] - pose[:, -1]
        goal = torch.stack(
            [dgoal[:, 0], dgoal[:, 1], torch.sin(dgoal[:, 2]), torch.cos(dgoal[:, 2])], dim=-1
        )
        last = torch.cat([batch["joints"][:, -1], batch["wrist"][:, -1]], dim=-1)
        return hist, goal, last

    def _origin(self) -> torch.Tensor:
        return torch.tensor(self.config.wrist_origin, dtype=torch.float32)

    def _object_frame_features(
        self, batch: Mapping[str, torch.Tensor]
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """:meth:`_features` in the current object frame; the last state's wrist part is its
        object-frame position and x-y-z angles."""
        pose = batch["object_pose"]
        ref = pose[:, -1]  # (B, 3)
        local = frames.planar_in_frame(pose, ref[:, None])  # (B, H, 3)
        pos, rot = frames.wrist_in_frame(batch["wrist"], ref[:, None], self._origin())
        hist = torch.cat(
            [
                batch["joints"],
                pos,
                frames.rotation_6d(rot),
                local[..., :2],
                torch.sin(local[..., 2:3]),
                torch.cos(local[..., 2:3]),
                se2_pose_features(pose, batch["goal"]),
                batch["contacts"],
                batch["forces"],
            ],
            dim=-1,
        )
        g = frames.planar_in_frame(batch["goal"], ref)  # (B, 3)
        goal = torch.stack([g[:, 0], g[:, 1], torch.sin(g[:, 2]), torch.cos(g[:, 2])], dim=-1)
        euler = frames.matrix_to_euler(rot[:, -1])
        last = torch.cat([batch["joints"][:, -1], pos[:, -1], euler], dim=-1)
        return hist, goal, last

    def _targets(self, batch: Mapping[str, torch.Tensor], last: torch.Tensor) -> torch.Tensor:
        wrist = batch["future_wrist"]
        if self.config.object_frame:
            ref = batch["object_pose"][:, -1:]  # (B, 1, 3)
            pos, rot = frames.wrist_in_frame(wrist, ref, self._origin())
            if self.config.wrist_rotation == "world":
                turn = rot @ frames.euler_to_matrix(last[:, -3:])[:, None].transpose(-1, -2)
                joints = batch["future_joints"] - last[:, None, : self.config.n_joints]
                moved = pos - last[:, None, -6:-3]
                return torch.cat([joints, moved, frames.rotation_log(turn)], dim=-1)
            wrist = torch.cat([pos, frames.matrix_to_euler(rot)], dim=-1)
        future = torch.cat([batch["future_joints"], wrist], dim=-1)
        offsets = future - last[:, None]  # (B, Tf, Ds)
        # wrist roll, pitch, yaw offsets across the +-pi seam are small turns, not 2 pi jumps
        angles = wrap_angle(offsets[..., -3:])
        return torch.cat([offsets[..., :-3], angles], dim=-1)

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
        if c.object_frame and c.wrist_rotation == "world":  # turn the last orientation
            turn = frames.rotation_exp(offsets[..., -3:])
            rot = turn @ frames.euler_to_matrix(last[:, -3:])[:, None]
            states = torch.cat(
                [offsets[..., :-3] + last[:, None, :-3], frames.matrix_to_euler(rot)], dim=-1
            )
        else:
            states = offsets + last[:, None]
        joints, wrist = states[..., : c.n_joints], states[..., c.n_joints :]
        if c.object_frame:
            ref = batch["object_pose"][:, -1:]  # (B, 1, 3)
            near = batch["wrist"][:, -1:, 3:]
            wrist = frames.wrist_from_frame(
                wrist[..., :3], wrist[..., 3:], ref, self._origin(), near
            )
        return DexMoveAction(joints, wrist)
