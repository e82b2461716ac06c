"""The frozen base policy of a primitive skill: a conditional flow-matching action-chunk policy.

As in DexCompose, the policy reads the last ``history`` (2) observations and predicts a horizon
of ``horizon`` 28-D actions, of which the first ``execute`` are executed before it replans
(receding horizon; ``execute = 1``: it replans every control step). Executing a few actions of
a chunk keeps the chunk's own smoothness: replanning every step lets the first action's
training error (of the order of one step's motion) change direction from step to step.

With ``ensemble`` (temporal ensembling, Zhao et al., 2023, ACT) the policy still predicts every
``execute`` steps but executes, at each step, the weighted mean of every stored chunk's action
for that step (weight ``exp(-ensemble_decay * age)``, age in steps since the chunk was
predicted): a chunk boundary then no longer jumps from an old chunk's far, open-loop action to a
new chunk's first one. A held thin stick moves with the wrist, and a 1 mm jump of the wrist
target in one 20 ms step is the 5 cm/s that a hold's stillness test allows.

The network (:class:`SkillFlowNet`) is a velocity MLP conditioned on the
normalized observation history and the flow time; the chunk it generates is the normalized
joint targets minus the current joint state (``relative``; or the absolute targets). Training is
:func:`stages.policies.flow.flow_matching_loss`; sampling integrates
:func:`stages.policies.flow.sample_flow` in ``sampler_steps`` Euler steps from noise drawn by a
generator seeded at :meth:`FlowSkillPolicy.reset` (``temperature`` scales it; 0: from the noise
mean, deterministic).

A trained policy is a checkpoint directory (:mod:`stages.policies.checkpoint`: ``config.json``
with the network config and the skill, ``model.pt``) loaded with :func:`load_policy`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from pipeline.schema import Validated, param
from stages.policies import flow
from stages.policies.base import PolicyModel, seeded
from stages.policies.checkpoint import CheckpointError, load_model, read_config, save_checkpoint
from stages.policies.common import PolicyConfigError, PolicyError
from stages.policies.layers import TimeEmbedding, mlp
from stages.policies.normalize import Normalizer
from stages.primitives.skill import BasePolicy, SkillError

__all__ = [
    "BatchedFlowPolicy",
    "FlowSkillPolicy",
    "SkillFlowConfig",
    "SkillFlowNet",
    "load_policy",
    "save_policy",
]


@dataclass(frozen=True)
class SkillFlowConfig(Validated, section="SkillFlowConfig", error=PolicyConfigError):
    """The base policy's network."""

    obs_dim: int = param(37, "Numbers per observation.", range=(1, None))
    action_dim: int = param(28, "Numbers per action (p, r, q).", range=(1, None))
    history: int = param(2, "Observations the policy reads (the seed: 2).", range=(1, None))
    horizon: int = param(8, "Actions per predicted chunk.", range=(1, None))
    width: int = param(256, "Hidden width of the velocity MLP.", range=(8, None))
    depth: int = param(3, "Hidden layers of the velocity MLP.", range=(1, None))
    time_dim: int = param(32, "Flow-time embedding width.", range=(2, None))
    sampler_steps: int = param(4, "Euler steps of the flow ODE per action.", range=(1, None))
    temperature: float = param(0.0, "Scale of the sampler's initial noise.", range=(0.0, None))
    relative: bool = param(
        True,
        "Chunks relative to the current joint state (more precise where the joints move "
        "little per step) instead of absolute joint targets.",
    )
    init_seed: int = param(0, "Seed of the parameter initialization.", range=(0, None))


class SkillFlowNet(PolicyModel):
    """Velocity field ``u(x_t, t | obs history)`` over normalized action chunks."""

    kind = "skill_flow"
    config_cls = SkillFlowConfig

    def __init__(self, config: SkillFlowConfig) -> None:
        super().__init__()
        self.config = c = config
        with seeded(c.init_seed):
            self.obs_norm = Normalizer((c.obs_dim,), "obs")
            self.chunk_norm = Normalizer((c.horizon, c.action_dim), "chunk")
            self.time = TimeEmbedding(c.time_dim)
            n_in = c.history * c.obs_dim + c.horizon * c.action_dim + c.time_dim
            self.net = mlp([n_in, *([c.width] * c.depth), c.horizon * c.action_dim])

    def batch_spec(self) -> dict[str, tuple[int, ...]]:
        c = self.config
        return {"obs": (c.history, c.obs_dim), "actions": (c.horizon, c.action_dim)}

    def _chunk(self, obs: torch.Tensor | np.ndarray, actions):
        """The chunk the flow generates: the actions, minus the newest observation's joint
        state when ``relative``."""
        if not self.config.relative:
            return actions
        return actions - obs[:, -1:, : self.config.action_dim]

    def fit_normalization(self, arrays: Mapping[str, np.ndarray]) -> None:
        obs = np.asarray(arrays["obs"], dtype=np.float64)
        self.obs_norm.fit(obs)
        self.chunk_norm.fit(self._chunk(obs, np.asarray(arrays["actions"], dtype=np.float64)))

    def velocity(self, obs: torch.Tensor):
        """The velocity field with the condition ``obs`` (B, history, obs_dim) baked in."""
        cond = self.obs_norm.normalize(obs).flatten(1)
        c = self.config

        def u(x: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
            h = torch.cat([cond, x.flatten(1), self.time(t)], dim=-1)
            return self.net(h).view(-1, c.horizon, c.action_dim)

        return u

    def loss(self, batch, generator=None) -> torch.Tensor:
        self.check_batch(batch, ("obs", "actions"))
        x1 = self.chunk_norm.normalize(self._chunk(batch["obs"], batch["actions"]))
        return flow.flow_matching_loss(self.velocity(batch["obs"]), x1, generator)

    @torch.no_grad()
    def sample(self, obs: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        """Action chunks (absolute actions) from noise.  # (B, horizon, action_dim)"""
        z = flow.sample_flow(self.velocity(obs), noise, self.config.sampler_steps)
        out = self.chunk_norm.denormalize(z)
        return out + obs[:, -1:, : self.config.action_dim] if self.config.relative else out


class FlowSkillPolicy(BasePolicy):
    """A frozen :class:`SkillFlowNet` behind the :class:`BasePolicy` interface.

    Args:
        skill: the skill it was trained for.
        net: the trained network (eval mode).
        seed: seed of the sampler noise stream (restarted by :meth:`reset`).
        execute: actions of every predicted chunk executed before the next prediction, in
            ``1 .. horizon``; :meth:`act` then returns the stored chunk's next action and
            reads its history only when it predicts.
    """

    def __init__(
        self,
        skill: str,
        net: SkillFlowNet,
        seed: int = 0,
        execute: int = 1,
        ensemble: bool = False,
        ensemble_decay: float = 0.0,
    ) -> None:
        self.skill = skill
        self.net = net.eval()
        self.history = net.config.history
        self.seed = int(seed)
        self.execute = int(execute)
        self.ensemble = bool(ensemble)
        self.ensemble_decay = float(ensemble_decay)
        if not 1 <= self.execute <= net.config.horizon:
            raise SkillError(
                f"{skill}: execute {execute} must be in 1 .. horizon ({net.config.horizon})"
            )
        if not (np.isfinite(self.ensemble_decay) and self.ensemble_decay >= 0.0):
            raise SkillError(f"{skill}: ensemble_decay {ensemble_decay} must be >= 0")
        self.reset()

    def reset(self) -> None:
        """Restart the sampler noise stream and drop the stored chunks (a new episode)."""
        self.noise = torch.Generator().manual_seed(self.seed)
        self._pending: list[np.ndarray] = []
        self._chunks: list[tuple[int, np.ndarray]] = []  # (step predicted at, chunk)
        self._step = 0

    def act_chunk(self, obs_history: np.ndarray) -> np.ndarray:
        """The whole predicted horizon.  # (horizon, action_dim)"""
        c = self.net.config
        h = np.asarray(obs_history, dtype=np.float32)
        if h.shape != (c.history, c.obs_dim):
            raise SkillError(
                f"{self.skill}: obs_history shape {h.shape}, expected ({c.history}, {c.obs_dim})"
            )
        noise = torch.randn((1, c.horizon, c.action_dim), generator=self.noise) * c.temperature
        return self.net.sample(torch.from_numpy(h)[None], noise)[0].numpy().astype(np.float64)

    def act(self, obs_history: np.ndarray) -> np.ndarray:
        if not self.ensemble:
            if not self._pending:
                self._pending = list(self.act_chunk(obs_history)[: self.execute])
            return self._pending.pop(0)
        t, horizon = self._step, self.net.config.horizon
        if t % self.execute == 0:
            self._chunks = [(s, c) for s, c in self._chunks if t - s < horizon]
            self._chunks.append((t, self.act_chunk(obs_history)))
        ages = np.array([t - s for s, _ in self._chunks], dtype=np.float64)
        weights = np.exp(-self.ensemble_decay * ages)
        actions = np.stack([c[t - s] for s, c in self._chunks])
        self._step += 1
        return weights @ actions / weights.sum()


class BatchedFlowPolicy:
    """``num_envs`` episodes of one frozen policy acted together (composition's vectorized
    environments): per environment the state of a :class:`FlowSkillPolicy` (its own noise
    generator, stored chunks and step counter), and one network call for every environment
    that predicts at a step.

    Per environment the chunking and ensembling are :meth:`FlowSkillPolicy.act`'s and the
    noise is drawn from the environment's own generator as there. With ``exact`` the network
    runs on each predicting row alone (batch 1, as the single-environment path does), so the
    actions are bit-identical to a :class:`FlowSkillPolicy` with the same seed. Otherwise the
    predicting rows go through the network in blocks of ``block`` rows (the last padded with
    zeros): a batch-1 matrix product uses another BLAS kernel than a batched one, whose float32
    results differ in the last bits (~1e-6), so bit identity with the single path needs
    ``exact``; a fixed block size keeps every row's result independent of how many and which
    other environments predict with it (tests/stages/primitives/test_policy_batched.py).

    Args:
        policy: the frozen policy (network and execution settings).
        num_envs: environments.
        block: rows per network call (>= 8; small batches take yet another kernel).
        exact: run every prediction at batch 1 (bit-identical to the single path; slower).
    """

    def __init__(
        self, policy: FlowSkillPolicy, num_envs: int, block: int = 16, exact: bool = False
    ) -> None:
        if block < 8:
            raise SkillError(f"{policy.skill}: block {block} must be >= 8")
        self.policy, self.net = policy, policy.net
        self.history = policy.history
        self.num_envs, self.block, self.exact = int(num_envs), int(block), bool(exact)
        self._envs = [
            FlowSkillPolicy(
                policy.skill, policy.net, 0, policy.execute, policy.ensemble, policy.ensemble_decay
            )
            for _ in range(self.num_envs)
        ]

    def reset(self, env: int, seed: int) -> None:
        """Start environment ``env``'s episode with sampler seed ``seed``."""
        p = self._envs[env]
        p.seed = int(seed)
        p.reset()

    def _needs_chunk(self, p: FlowSkillPolicy) -> bool:
        return (p._step % p.execute == 0) if p.ensemble else not p._pending

    def _predict(self, histories: np.ndarray, noise: torch.Tensor) -> np.ndarray:
        obs = torch.from_numpy(np.asarray(histories, dtype=np.float32))
        if self.exact:
            out = [self.net.sample(obs[i : i + 1], noise[i : i + 1]) for i in range(len(obs))]
            return torch.cat(out).numpy().astype(np.float64)
        chunks, b = [], self.block
        for s in range(0, len(obs), b):
            o, z = obs[s : s + b], noise[s : s + b]
            pad = b - len(o)
            if pad:
                o = torch.cat([o, torch.zeros((pad, *o.shape[1:]), dtype=o.dtype)])
                z = torch.cat([z, torch.zeros((pad, *z.shape[1:]), dtype=z.dtype)])
            chunks.append(self.net.sample(o, z)[: b - pad])
        return torch.cat(chunks).numpy().astype(np.float64)

    def act(self, histories: np.ndarray, envs) -> np.ndarray:
        """The actions of environments ``envs`` now.

        Args:
            histories: each listed environment's last ``history`` observations, oldest
                first.  # (len(envs), history, obs_dim)
            envs: environment indices (each at most once).

        Returns:
            (len(envs), action_dim) actions.
        """
        c = self.net.config
        envs = [int(e) for e in envs]
        histories = np.asarray(histories)
        if histories.shape != (len(envs), c.history, c.obs_dim):
            raise SkillError(
                f"{self.policy.skill}: histories shape {histories.shape}, expected "
                f"({len(envs)}, {c.history}, {c.obs_dim})"
            )
        need = [k for k, e in enumerate(envs) if self._needs_chunk(self._envs[e])]
        if need:
            noise = torch.cat(
                [
                    torch.randn((1, c.horizon, c.action_dim), generator=self._envs[envs[k]].noise)
                    * c.temperature
                    for k in need
                ]
            )
            new = self._predict(histories[need], noise)
        out = np.empty((len(envs), c.action_dim))
        fresh = dict(zip(need, new, strict=True)) if need else {}
        for k, e in enumerate(envs):
            out[k] = self._advance(self._envs[e], fresh.get(k))
        return out

    @staticmethod
    def _advance(p: FlowSkillPolicy, chunk) -> np.ndarray:
        """:meth:`FlowSkillPolicy.act` with the chunk already predicted (when one was due)."""
        if not p.ensemble:
            if not p._pending:
                p._pending = list(chunk[: p.execute])
            return p._pending.pop(0)
        t, horizon = p._step, p.net.config.horizon
        if t % p.execute == 0:
            p._chunks = [(s, ch) for s, ch in p._chunks if t - s < horizon]
            p._chunks.append((t, chunk))
        ages = np.array([t - s for s, _ in p._chunks], dtype=np.float64)
        weights = np.exp(-p.ensemble_decay * ages)
        actions = np.stack([ch[t - s] for s, ch in p._chunks])
        p._step += 1
        return weights @ actions / weights.sum()


def save_policy(
    path: str | Path,
    skill: str,
    net: SkillFlowNet,
    extra=None,
    execute: int = 1,
    ensemble: bool = False,
    ensemble_decay: float = 0.0,
) -> Path:
    """Write a trained policy as a checkpoint directory (config + state dict; how it executes
    its chunks, ``execute``, ``ensemble`` and ``ensemble_decay``, rides in the config's
    ``extra``)."""
    run = {"execute": int(execute), "ensemble": bool(ensemble)}
    run["ensemble_decay"] = float(ensemble_decay)
    return save_checkpoint(path, net, extra={"skill": skill, **run, **dict(extra or {})})


def load_policy(path: str | Path, seed: int = 0) -> FlowSkillPolicy:
    """Load a frozen base policy from its checkpoint directory (``execute`` as saved; 1 for a
    checkpoint that does not say).

    Raises:
        SkillError: one line naming the path, for a missing, corrupt or foreign checkpoint.
    """
    try:
        meta = read_config(path)
        if meta.get("kind") != SkillFlowNet.kind:
            raise CheckpointError(
                f"checkpoint {path} holds a {meta.get('kind')!r} model, not a skill_flow policy"
            )
        net = load_model(path)
    except (CheckpointError, PolicyError) as exc:
        raise SkillError(str(exc).splitlines()[0]) from None
    extra = meta.get("extra", {})
    try:
        execute = int(extra.get("execute", 1))
        decay = float(extra.get("ensemble_decay", 0.0))
    except (TypeError, ValueError):
        raise SkillError(
            f"checkpoint {path}: execute {extra.get('execute')!r} / ensemble_decay "
            f"{extra.get('ensemble_decay')!r} is not a number"
        ) from None
    ensemble = extra.get("ensemble", False)
    if not isinstance(ensemble, bool):
        raise SkillError(f"checkpoint {path}: ensemble {ensemble!r} is not true or false")
    return FlowSkillPolicy(str(extra.get("skill", "")), net, seed, execute, ensemble, decay)
