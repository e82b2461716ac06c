"""The residual environments the compose stage's PPO trains (issue 28), both
:class:`~stages.compose.protocol.ResidualEnv` s over a :class:`~stages.compose.vec_env.
CompositeVecEnv`.

:class:`StabilizerEnv` (π_A^res, one per Task-A skill, trained in isolation): an episode starts
from a held state drawn from the library (exact restore; the fixture stays parked), then
``transition_steps`` control steps of the scripted transition (wrist to Task B's start, released
fingers opening) followed by random disturbances (:class:`~stages.compose.terms.Disturbance`:
wrist targets, released-finger targets, pushes on the object) until ``max_episode_steps``. The
action is ``u ∈ [-1, 1]^P`` on the P preserved joints: their targets are ``q_hold + β ⊙ u``
(:func:`~stages.compose.synthesis.stabilizer_command`, per-joint ``beta``); Task A commands no
wrist motion and nothing outside its joints (:func:`~stages.compose.synthesis.synthesize`).
Observation and reward: :mod:`stages.compose.terms` (``stabilizer_obs``, ``stabilizer_reward``).
The episode terminates when the object is dropped (not retained, :data:`RETAIN_TRANSLATION`).
Which fingers are preserved: the finger mask given (a Task-A skill has one stabilizer, trained
on the union of its pairs' preserved fingers or one pair's mask, the learner's choice).

Both environments draw episode ``e`` of environment ``i`` from ``item_rng(item_seed(seed, i),
e)`` (``seed`` from :meth:`reset`), so an environment's episodes do not depend on ``num_envs``.
The Task-B residual environments are :mod:`stages.compose.task_b_env`.
"""

from __future__ import annotations

import numpy as np

from pipeline.registry import item_rng, item_seed
from stages.compose.protocol import StepResult
from stages.compose.synthesis import stabilizer_command, synthesize
from stages.compose.terms import (
    Disturbance,
    RewardWeights,
    object_terms,
    phase,
    stabilizer_obs,
    stabilizer_reward,
)
from stages.compose.vec_env import CompositeVecEnv, PairWorld
from stages.primitives.reader import SkillError

__all__ = ["CONTACT_FORCE", "StabilizerEnv", "beta_vector"]

CONTACT_FORCE = 0.05
"""A finger touches the object above this normal force [N] (the held states' threshold)."""


def beta_vector(beta, joints: list[str]) -> np.ndarray:
    """Per-joint bounds: a number for every joint, or a mapping joint name -> bound with a
    ``"default"`` entry.  # (len(joints),)

    Raises:
        SkillError: a negative bound or an unknown joint name.
    """
    if isinstance(beta, dict):
        unknown = sorted(set(beta) - set(joints) - {"default"})
        if unknown:
            raise SkillError(f"beta names unknown joints {unknown}; valid: {joints}")
        out = np.array([float(beta.get(j, beta.get("default", 0.0))) for j in joints])
    else:
        out = np.full(len(joints), float(beta))
    if not np.all(np.isfinite(out)) or np.any(out < 0):
        raise SkillError(f"beta must be finite and >= 0, got {out.tolist()}")
    return out


class StabilizerEnv:
    """The Task-A stabilizer's training environment (module docstring).

    Args:
        world: the pair whose scene and held states it uses (the fixture stays parked).
        num_envs: environments.
        finger_mask: the preserved fingers (digits; None: the pair's mask).
        beta: per-joint bound of the residual [rad] (number or {joint: bound, "default": b}).
        max_episode_steps: control steps per episode.
        transition_steps: scripted transition steps at the start of every episode (0: none).
        disturbance: the random disturbances (None: the defaults).
        weights: the reward weights (None: the defaults).
        control_dt: seconds per control step.
    """

    def __init__(
        self,
        world: PairWorld,
        num_envs: int,
        finger_mask: str | None = None,
        beta=0.15,
        max_episode_steps: int = 150,
        transition_steps: int = 25,
        disturbance: Disturbance | None = None,
        weights: RewardWeights | None = None,
        control_dt: float = 0.02,
    ):
        self.pool = CompositeVecEnv(world, num_envs, control_dt, finger_mask)
        p = self.pool
        if len(p.preserved) == 0:
            raise SkillError(f"mask {p.finger_mask} preserves no finger: nothing to stabilize")
        joints = list(p.cs.scene.hand.finger_joints)
        self.beta = beta_vector(beta, [joints[j] for j in p.preserved])
        self.num_envs, self.act_dim = p.num_envs, len(p.preserved)
        self.obs_dim = 4 * self.act_dim + 53
        self.max_episode_steps = int(max_episode_steps)
        self.transition_steps = int(transition_steps)
        if self.max_episode_steps <= self.transition_steps:
            raise SkillError("max_episode_steps must exceed transition_steps")
        self.disturbance = disturbance = disturbance or Disturbance()
        self.weights = weights or RewardWeights()
        n, a = self.num_envs, len(p.m_a)
        self.t = np.zeros(n, dtype=int)
        self.episode = np.zeros(n, dtype=int)
        self.prev_u = np.zeros((n, self.act_dim))
        self.base = np.zeros((n, a))
        self._rng: list[np.random.Generator] = [np.random.default_rng(0)] * n
        self._seeds = np.zeros(n, dtype=np.int64)
        self._wrist = np.zeros((n, 2, 6))  # segment start, end
        self._center = np.zeros((n, 6))  # the wrist the disturbances are drawn around
        self._fingers = np.zeros((n, 2, len(p.released)))
        self._seg = max(1, int(round(disturbance.interval / p.control_dt)))
        self._pi = 6 + p.preserved

    # ---- episodes -------------------------------------------------------------------------

    def reset(self, seed: int) -> np.ndarray:
        self._seeds = np.array([item_seed(seed, i) for i in range(self.num_envs)])
        self.episode[:] = 0
        return np.stack([self._start(i) for i in range(self.num_envs)]).astype(np.float32)

    def _start(self, i: int) -> np.ndarray:
        p = self.pool
        rng = item_rng(int(self._seeds[i]), int(self.episode[i]))
        self._rng[i] = rng
        p.restore(i, int(rng.integers(p.world.library.size)))
        p.begin_transition(i)
        self.t[i] = 0
        self.prev_u[i] = 0.0
        self._wrist[i] = p.transition_from[i, :6]
        self._fingers[i] = p.q_hold[i, 6 + p.released]
        self.base[i] = p.q_hold[i]
        return self._obs(i)

    def _phase(self, i: int) -> tuple[float, float]:
        return phase(self.t[i] < self.transition_steps, self.t[i] * self.pool.control_dt)

    def _obs(self, i: int, terms: np.ndarray | None = None) -> np.ndarray:
        p = self.pool
        return stabilizer_obs(
            p.cs,
            p.datas[i],
            p.preserved,
            self.prev_u[i],
            self.base[i],
            self._phase(i),
            CONTACT_FORCE,
            terms,
        )

    def _base_action(self, i: int) -> np.ndarray:
        """The disturbing base action of env ``i`` at its step ``t`` (and the push)."""
        p, t, d = self.pool, int(self.t[i]), self.disturbance
        if t < self.transition_steps:
            return p.transition_action(i, (t + 1) / self.transition_steps)
        k = t - self.transition_steps
        rng, r = self._rng[i], 6 + p.released
        if k % self._seg == 0:
            if k == 0:  # the first segment starts where the transition ended
                end = p.transition_action(i, 1.0)
                self._center[i] = end[:6]
                self._wrist[i, 1], self._fingers[i, 1] = end[:6], end[r]
            self._wrist[i, 0], self._fingers[i, 0] = self._wrist[i, 1], self._fingers[i, 1]
            self._wrist[i, 1] = d.draw_wrist(rng, self._center[i])
            self._fingers[i, 1] = d.draw_fingers(rng, p.q_hold[i, r], p.lo[r], p.hi[r])
            p.push(i, d.draw_push(rng, p.object_weight))
        s = (k % self._seg + 1) / self._seg
        a = p.q_hold[i].copy()
        a[:6] = (1 - s) * self._wrist[i, 0] + s * self._wrist[i, 1]
        a[r] = (1 - s) * self._fingers[i, 0] + s * self._fingers[i, 1]
        return a

    # ---- stepping -------------------------------------------------------------------------

    def step(self, action: np.ndarray) -> StepResult:
        p, n = self.pool, self.num_envs
        u = np.clip(np.nan_to_num(np.asarray(action, dtype=np.float64)), -1.0, 1.0)
        if u.shape != (n, self.act_dim):
            raise SkillError(f"action shape {u.shape}, expected ({n}, {self.act_dim})")
        rows = list(range(n))
        actions = np.empty((n, len(p.m_a)))
        for i in rows:
            self.base[i] = self._base_action(i)
            a_a = np.zeros(len(p.m_a))
            a_a[self._pi] = stabilizer_command(
                p.q_hold[i, self._pi], u[i], self.beta, p.lo[self._pi], p.hi[self._pi]
            )
            actions[i] = synthesize(a_a, self.base[i], p.m_a, p.m_b)
        p.apply(rows, actions)
        p.step(rows)
        obs = np.empty((n, self.obs_dim))
        reward = np.zeros(n)
        term, trunc = np.zeros(n, dtype=bool), np.zeros(n, dtype=bool)
        info: dict[str, np.ndarray] = {}
        final = np.zeros((n, self.obs_dim), dtype=np.float32)
        for i in rows:
            self.t[i] += 1
            disp, rot = p.offsets(i)
            finite = bool(np.isfinite(p.datas[i].qpos).all())
            dropped = (not finite) or disp >= 0.05
            # the object terms once: the speed term and the next observation share them
            o_terms = object_terms(p.cs, p.datas[i]) if finite else None
            speed = float(np.linalg.norm(o_terms[7:10])) if finite else 0.0
            terms = stabilizer_reward(
                self.weights, disp if finite else 1.0, rot, speed, u[i], self.prev_u[i], dropped
            )
            reward[i] = sum(terms.values())
            for k, v in terms.items():
                info.setdefault(f"reward/{k}", np.zeros(n))[i] = v
            self.prev_u[i] = u[i]
            term[i] = dropped
            trunc[i] = (not dropped) and self.t[i] >= self.max_episode_steps
            info.setdefault("success", np.zeros(n, dtype=bool))[i] = trunc[i]
            info.setdefault("displacement", np.zeros(n))[i] = disp if finite else np.nan
            obs[i] = self._obs(i, o_terms) if finite else 0.0
            if term[i] or trunc[i]:
                final[i] = obs[i]
                self.episode[i] += 1
                obs[i] = self._start(i)
        info["final_obs"] = final
        return StepResult(obs.astype(np.float32), reward.astype(np.float32), term, trunc, info)
