"""Contact-building policy: flow matching from an object point cloud and goal to a hand pose.

The generated quantity is the initial hand configuration ``(wrist x, y, z [m], roll, pitch,
yaw [rad], finger joints [rad])`` in the object frame, as stored in the contacts artifact. The
condition is a PointNet embedding (shared per-point MLP, max-pool; invariant to point order) of
the object point cloud in the object frame [m] together with the goal pose features
(x, y [m], sin, cos of yaw). The velocity network is a residual MLP whose blocks are modulated
(FiLM) by the condition and the flow-time embedding. Contact configurations are multi-modal
(several good grasps per object), which the flow models without mode averaging.

With ``anchor = "top"`` the generated wrist position is relative to an anchor read off the
cloud itself: the centre of its bounding box on the table (x, y) and its highest point (z).
Hands sit at a similar height above the top of every object (the fingers reach down over it),
so a taller or shorter object shifts the placement with its top instead of leaving the wrist
at the heights seen in training; the flow then only models the object-relative part. The
anchor is a pure function of the cloud the policy is given, so it adds no information.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from pipeline.schema import param
from stages.policies import flow
from stages.policies.base import PolicyModel, as_tensor_dict, seeded
from stages.policies.common import PolicyConfigError, check_batch, require
from stages.policies.layers import TimeEmbedding, mlp
from stages.policies.normalize import Normalizer
from stages.policies.settings import ANCHORS, ContactSettings

__all__ = ["ANCHORS", "ContactPolicy", "ContactPolicyConfig"]


@dataclass(frozen=True)
class ContactPolicyConfig(ContactSettings, section="ContactPolicyConfig", error=PolicyConfigError):
    """Contact-building policy hyperparameters: the train stage's settings
    (:class:`ContactSettings`) and what the stage fills in."""

    n_joints: int = param(22, "Finger joints of the hand.", range=(1, None))
    sampler: str = param("euler", "ODE sampler.", choices=flow.SAMPLERS)
    time_sampling: str = param(
        "uniform", "Flow-time distribution in training.", choices=flow.TIME_SAMPLINGS
    )
    init_seed: int = param(0, "Seed of the parameter initialization.", range=(0, None))

    @property
    def hand_dim(self) -> int:
        """Hand-configuration width: wrist pose (6) + finger joints."""
        return 6 + self.n_joints


class _FiLMBlock(nn.Module):
    def __init__(self, d: int) -> None:
        super().__init__()
        self.norm = nn.LayerNorm(d, elementwise_affine=False)
        self.film = nn.Linear(d, 2 * d)
        self.net = mlp([d, 2 * d, d])
        nn.init.zeros_(self.net[-1].weight)
        nn.init.zeros_(self.net[-1].bias)

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        scale, shift = self.film(cond).chunk(2, dim=-1)
        return x + self.net(self.norm(x) * (1.0 + scale) + shift)


class ContactPolicy(PolicyModel):
    """Flow-matching contact-building policy; see the module docstring."""

    kind = "contact"
    config_cls = ContactPolicyConfig

    def __init__(self, config: ContactPolicyConfig) -> None:
        super().__init__()
        require(
            isinstance(config, ContactPolicyConfig), "config", type(config), "a ContactPolicyConfig"
        )
        self.config = c = config
        d = c.d_model
        with seeded(c.init_seed):
            self.point_norm = Normalizer((3,), "points")
            self.goal_norm = Normalizer((4,), "goal_features")
            self.hand_norm = Normalizer((c.hand_dim,), "hand")
            self.point_net = mlp([3, c.point_width // 2, c.point_width])
            self.cond_net = mlp([c.point_width + 4, d, d])
            self.time_emb = TimeEmbedding(d)
            self.hand_in = nn.Linear(c.hand_dim, d)
            self.blocks = nn.ModuleList(_FiLMBlock(d) for _ in range(c.n_blocks))
            self.out_norm = nn.LayerNorm(d)
            self.velocity_out = nn.Linear(d, c.hand_dim)

    def batch_spec(self) -> dict[str, tuple[int, ...]]:
        c = self.config
        return {"points": (c.n_points, 3), "goal": (3,), "hand": (c.hand_dim,)}

    @staticmethod
    def _goal_features(goal: torch.Tensor) -> torch.Tensor:
        return torch.stack(
            [goal[:, 0], goal[:, 1], torch.sin(goal[:, 2]), torch.cos(goal[:, 2])], dim=-1
        )

    def anchor(self, points: torch.Tensor) -> torch.Tensor:
        """The wrist-position anchor of clouds ``points`` (B, N, 3) [m]: bounding-box centre
        x, y and highest z with ``anchor = "top"``, else zeros.  # (B, 3)"""
        if self.config.anchor == "none":
            return torch.zeros(points.shape[0], 3, dtype=points.dtype)
        lo, hi = points.amin(dim=1), points.amax(dim=1)
        return torch.cat([0.5 * (lo[:, :2] + hi[:, :2]), hi[:, 2:]], dim=-1)

    def _shift(self, hand: torch.Tensor, points: torch.Tensor, sign: float) -> torch.Tensor:
        """``hand`` with ``sign`` times the anchor added to its wrist position."""
        a = self.anchor(points)
        return torch.cat([hand[:, :3] + sign * a, hand[:, 3:]], dim=-1)

    def fit_normalization(self, arrays: Mapping[str, np.ndarray]) -> None:
        """Fit point, goal and hand-configuration statistics from training arrays."""
        spec = self.batch_spec()
        t = as_tensor_dict(arrays, tuple(spec))
        check_batch(t, spec, self.kind)
        self.point_norm.fit(t["points"])
        self.goal_norm.fit(self._goal_features(t["goal"]))
        self.hand_norm.fit(self._shift(t["hand"], t["points"], -1.0))

    def encode(self, batch: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """Condition vector of an object cloud and goal.  # (B, d_model)"""
        self.check_batch(batch, ("points", "goal"))
        per_point = self.point_net(self.point_norm.normalize(batch["points"]))  # (B, N, W)
        goal = self.goal_norm.normalize(self._goal_features(batch["goal"]))
        return self.cond_net(torch.cat([per_point.amax(dim=1), goal], dim=-1))

    def velocity(self, x: torch.Tensor, t: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        """Flow velocity of normalized hand configurations ``x`` (B, Dh) at times ``t`` (B,)."""
        c = cond + self.time_emb(t)
        h = self.hand_in(x)
        for block in self.blocks:
            h = block(h, c)
        return self.velocity_out(self.out_norm(h))

    def loss(
        self, batch: Mapping[str, torch.Tensor], generator: torch.Generator | None = None
    ) -> torch.Tensor:
        """Flow-matching loss of a batch keyed as :meth:`batch_spec`."""
        self.check_batch(batch, tuple(self.batch_spec()))
        cond = self.encode(batch)
        x1 = self.hand_norm.normalize(self._shift(batch["hand"], batch["points"], -1.0))
        return flow.flow_matching_loss(
            lambda x, t: self.velocity(x, t, cond), x1, generator, self.config.time_sampling
        )

    @torch.no_grad()
    def sample(
        self,
        batch: Mapping[str, torch.Tensor],
        steps: int | None = None,
        method: str | None = None,
        generator: torch.Generator | None = None,
        temperature: float = 1.0,
    ) -> torch.Tensor:
        """Sample initial hand configurations (wrist pose, finger joints).  # (B, 6 + n_joints)

        Args:
            batch: ``points`` (B, N, 3) [m] in the object frame and ``goal`` (B, 3).
            steps: sampler steps K (default ``config.sampler_steps``).
            method: ``"euler"`` or ``"heun"`` (default ``config.sampler``).
            generator: source of the initial noise.
            temperature: scale of the initial noise (0: the flow's deterministic sample from
                the prior's mean).
        """
        c = self.config
        cond = self.encode(batch)
        require(temperature >= 0.0, "temperature", temperature, "a value >= 0")
        x0 = temperature * torch.randn((cond.shape[0], c.hand_dim), generator=generator)
        x1 = flow.sample_flow(
            lambda x, t: self.velocity(x, t, cond),
            x0,
            steps or c.sampler_steps,
            method or c.sampler,
        )
        return self._shift(self.hand_norm.denormalize(x1), batch["points"], 1.0)
