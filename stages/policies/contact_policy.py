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

With ``frame = "goal"`` cloud, goal and hand are first turned about the vertical through the
cloud's centroid by the angle that points the goal's planar direction along +x (no turn for a
goal without one), the hand's wrist as :func:`~stages.relocation.geometry.rotate_sample` turns
it (slides about the centroid, orientation pre-multiplied by the turn; the scene's
``wrist_origin`` is needed). The flow is trained and sampled in that frame and the sample is
turned back, so the policy is equivariant to turns of the whole scene by construction and
need not learn that a push toward +y is a push toward +x turned: the expert's pinches and
pushes, each turned onto its goal, become one canonical placement per object and yaw change.

With ``score_weight > 0`` the policy also learns a placement score (:meth:`score`): a
classifier, on the same condition, of its training placements (positives) against copies of
them moved the ways a sample fails -- the wrist pushed 1-4 cm toward the cloud's vertical axis
(into the object) or away from it (off it), lifted or lowered 1-3 cm, or turned 45-180 deg
about that axis (the wrong side) -- each negative from the batch's own generator.
:meth:`sample_best` draws several samples and keeps the one the score ranks highest: a
learned choice from the cloud and the goal, nothing checked against the object itself.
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
    wrist_origin: tuple[float, float, float] = param(
        (0.0, 0.0, 0.0),
        "World position of the wrist at zero wrist action [m] (the scene's hand_pos; the goal "
        "frame turns wrist slides about the cloud's centroid).",
    )

    @property
    def hand_dim(self) -> int:
        """Hand-configuration width: wrist pose (6) + finger joints."""
        return 6 + self.n_joints


def _euler_xyz(angles: torch.Tensor) -> torch.Tensor:
    """Rotation matrices of intrinsic x-y-z Euler angles (B, 3) [rad].  # (B, 3, 3)"""
    a, b, c = angles.unbind(-1)
    ca, sa, cb, sb, cc, sc = a.cos(), a.sin(), b.cos(), b.sin(), c.cos(), c.sin()
    rows = [
        [cb * cc, -cb * sc, sb],
        [ca * sc + sa * sb * cc, ca * cc - sa * sb * sc, -sa * cb],
        [sa * sc - ca * sb * cc, sa * cc + ca * sb * sc, ca * cb],
    ]
    return torch.stack([torch.stack(r, -1) for r in rows], -2)


def _to_euler_xyz(m: torch.Tensor) -> torch.Tensor:
    """Intrinsic x-y-z Euler angles (B, 3) of rotation matrices (B, 3, 3) (pitch in
    [-pi/2, pi/2], as scipy's ``as_euler("XYZ")``)."""
    a = torch.atan2(-m[:, 1, 2], m[:, 2, 2])
    b = torch.asin(m[:, 0, 2].clamp(-1.0, 1.0))
    c = torch.atan2(-m[:, 0, 1], m[:, 0, 0])
    return torch.stack([a, b, c], -1)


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
            if c.score_weight > 0:
                self.score_net = mlp([d + c.hand_dim, d, d, 1])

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
        x, y and highest z with ``anchor = "top"``; lowest x, centre y, highest z with
        ``"back"`` (in the goal frame); else zeros.  # (B, 3)"""
        if self.config.anchor == "none":
            return torch.zeros(points.shape[0], 3, dtype=points.dtype)
        lo, hi = points.amin(dim=1), points.amax(dim=1)
        if self.config.anchor == "back":  # the goal frame's back: lowest x
            return torch.stack([lo[:, 0], 0.5 * (lo[:, 1] + hi[:, 1]), hi[:, 2]], dim=-1)
        return torch.cat([0.5 * (lo[:, :2] + hi[:, :2]), hi[:, 2:]], dim=-1)

    def goal_turn(self, points: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """The turn [rad] about the vertical that points each goal's planar direction along +x
        with ``frame = "goal"`` (0 for a goal within 1 mm of the start, and with ``frame =
        "table"``).  # (B,)"""
        if self.config.frame == "table":
            return torch.zeros(goal.shape[0], dtype=goal.dtype)
        far = goal[:, :2].norm(dim=-1) > 1e-3
        return torch.where(far, -torch.atan2(goal[:, 1], goal[:, 0]), torch.zeros_like(goal[:, 0]))

    def turn(
        self,
        points: torch.Tensor,
        goal: torch.Tensor,
        hand: torch.Tensor | None,
        angle: torch.Tensor,
        centre: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """Cloud (B, N, 3), goal (B, 3) and hand (B, 6 + J; or None) turned by ``angle`` (B,)
        about the vertical through ``centre`` (B, 2), as
        :func:`~stages.relocation.geometry.rotate_sample` turns one sample."""
        c, s = angle.cos(), angle.sin()
        rot = torch.stack([torch.stack([c, -s], -1), torch.stack([s, c], -1)], -2)  # (B, 2, 2)
        xy = torch.einsum("bij,bnj->bni", rot, points[..., :2] - centre[:, None]) + centre[:, None]
        points = torch.cat([xy, points[..., 2:]], -1)
        goal = torch.cat([torch.einsum("bij,bj->bi", rot, goal[:, :2]), goal[:, 2:]], -1)
        if hand is None:
            return points, goal, None
        origin = torch.as_tensor(self.config.wrist_origin, dtype=hand.dtype)[:2]
        wrist = torch.einsum("bij,bj->bi", rot, origin + hand[:, :2] - centre) + centre - origin
        rz = torch.zeros_like(hand[:, :3])
        rz[:, 2] = angle
        euler = _to_euler_xyz(_euler_xyz(rz) @ _euler_xyz(hand[:, 3:6]))
        return points, goal, torch.cat([wrist, hand[:, 2:3], euler, hand[:, 6:]], -1)

    def _canonical(
        self, points: torch.Tensor, goal: torch.Tensor, hand: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None, torch.Tensor, torch.Tensor]:
        """The scene in the policy's frame (``frame``), with the turn and its centre."""
        angle = self.goal_turn(points, goal)
        centre = points[..., :2].mean(dim=1)
        if self.config.frame == "table":
            return points, goal, hand, angle, centre
        return (*self.turn(points, goal, hand, angle, centre), angle, centre)

    def _shift(self, hand: torch.Tensor, points: torch.Tensor, sign: float) -> torch.Tensor:
        """``hand`` with ``sign`` times the anchor added to its wrist position."""
        a = self.anchor(points)
        return torch.cat([hand[:, :3] + sign * a, hand[:, 3:]], dim=-1)

    def fit_normalization(self, arrays: Mapping[str, np.ndarray]) -> None:
        """Fit point, goal and hand-configuration statistics from training arrays."""
        spec = self.batch_spec()
        t = as_tensor_dict(arrays, tuple(spec))
        check_batch(t, spec, self.kind)
        points, goal, hand, *_ = self._canonical(t["points"], t["goal"], t["hand"])
        self.point_norm.fit(points)
        self.goal_norm.fit(self._goal_features(goal))
        self.hand_norm.fit(self._shift(hand, points, -1.0))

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
        points, goal, hand, *_ = self._canonical(batch["points"], batch["goal"], batch["hand"])
        cond = self.encode({"points": points, "goal": goal})
        x1 = self.hand_norm.normalize(self._shift(hand, points, -1.0))
        loss = flow.flow_matching_loss(
            lambda x, t: self.velocity(x, t, cond), x1, generator, self.config.time_sampling
        )
        if self.config.score_weight <= 0:
            return loss
        neg = self.negatives(points, hand, generator)
        x0 = self.hand_norm.normalize(self._shift(neg, points, -1.0))
        logits = self._logits(torch.cat([cond, cond]), torch.cat([x1, x0]))
        labels = torch.cat([torch.ones(len(x1)), torch.zeros(len(x0))]).to(logits.dtype)
        bce = nn.functional.binary_cross_entropy_with_logits(logits, labels)
        return loss + self.config.score_weight * bce

    def negatives(
        self, points: torch.Tensor, hand: torch.Tensor, generator: torch.Generator | None
    ) -> torch.Tensor:
        """Copies of the placements ``hand`` (B, 6 + J) moved the ways a sample fails (module
        docstring), one kind per copy at random.  # (B, 6 + J)"""
        b = hand.shape[0]
        u = torch.rand((b, 3), generator=generator, dtype=hand.dtype)
        kind = torch.randint(0, 3, (b,), generator=generator)
        sign = torch.where(u[:, 0] < 0.5, -1.0, 1.0).to(hand.dtype)
        centre = points[..., :2].mean(dim=1)
        origin = torch.as_tensor(self.config.wrist_origin, dtype=hand.dtype)[:2]
        radial = origin + hand[:, :2] - centre
        radial = radial / radial.norm(dim=-1, keepdim=True).clamp_min(1e-6)
        out = hand.clone()
        step = sign * (0.01 + 0.03 * u[:, 1])  # 1-4 cm in or out
        out[:, :2] += torch.where((kind == 0)[:, None], step[:, None] * radial, 0.0)
        out[:, 2] += torch.where(kind == 1, sign * (0.01 + 0.02 * u[:, 1]), 0.0)  # 1-3 cm
        angle = torch.where(kind == 2, sign * (np.pi / 4 + 0.75 * np.pi * u[:, 2]), 0.0)
        turned = self.turn(points, torch.zeros_like(hand[:, :3]), out, angle, centre)[2]
        return torch.where((kind == 2)[:, None], turned, out)

    def _logits(self, cond: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        return self.score_net(torch.cat([cond, x], dim=-1))[:, 0]

    @torch.no_grad()
    def score(self, batch: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """The learned score (a logit: higher is a better placement) of hand configurations
        ``batch["hand"]`` for ``points`` and ``goal`` (table frame, as :meth:`sample` takes
        them and returns hands).  # (B,)"""
        require(
            self.config.score_weight > 0,
            "score_weight",
            self.config.score_weight,
            "> 0 (a policy trained with a placement score)",
        )
        self.check_batch(batch, ("points", "goal", "hand"))
        points, goal, hand, *_ = self._canonical(batch["points"], batch["goal"], batch["hand"])
        cond = self.encode({"points": points, "goal": goal})
        return self._logits(cond, self.hand_norm.normalize(self._shift(hand, points, -1.0)))

    @torch.no_grad()
    def sample_best(
        self,
        batch: Mapping[str, torch.Tensor],
        n: int,
        generator: torch.Generator | None = None,
        temperature: float = 1.0,
    ) -> torch.Tensor:
        """Per scene of ``batch``, ``n`` samples (:meth:`sample`, drawn in one batch: scene
        ``i``'s are rows ``i * n ... i * n + n - 1``) and the one :meth:`score` ranks highest;
        ``n = 1`` is :meth:`sample` itself.  # (B, 6 + n_joints)"""
        require(n >= 1, "n", n, ">= 1")
        if n == 1:
            return self.sample(batch, generator=generator, temperature=temperature)
        many = {k: v.repeat_interleave(n, dim=0) for k, v in batch.items()}
        hands = self.sample(many, generator=generator, temperature=temperature)
        scores = self.score({**many, "hand": hands}).reshape(-1, n)
        best = scores.argmax(dim=1) + n * torch.arange(scores.shape[0])
        return hands[best]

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
        self.check_batch(batch, ("points", "goal"))
        points, goal, _, angle, centre = self._canonical(batch["points"], batch["goal"])
        cond = self.encode({"points": points, "goal": goal})
        require(temperature >= 0.0, "temperature", temperature, "a value >= 0")
        x0 = temperature * torch.randn((cond.shape[0], c.hand_dim), generator=generator)
        x1 = flow.sample_flow(
            lambda x, t: self.velocity(x, t, cond),
            x0,
            steps or c.sampler_steps,
            method or c.sampler,
        )
        hand = self._shift(self.hand_norm.denormalize(x1), points, 1.0)
        if c.frame == "table":
            return hand
        return self.turn(points, goal, hand, -angle, centre)[2]
