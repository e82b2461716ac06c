"""Expert rollouts with DART-style noise injection, generic over any SkillEnv and Expert.

DART (Laskey et al., 2017): the *executed* action is the expert's action plus Gaussian noise, so
the demonstrations visit the states a slightly-off learned policy drifts into; the *recorded*
label is the expert's clean action in those states, which teaches the recovery. Noise is per
action group: wrist translation [m], wrist rotation [rad], finger joint targets [rad], and the
executed action is clipped to the scene's action range.

One episode is a pure function of ``(env, expert class, seed, noise)``: the episode's pose stream
and its noise stream are two children of ``numpy.random.SeedSequence(seed)``.
"""

from __future__ import annotations

import time
from typing import NamedTuple

import numpy as np

from stages.primitives.skill import Expert, SkillEnv, SkillError

__all__ = ["CLEAN", "Episode", "Noise", "rollout"]


class Noise(NamedTuple):
    """Standard deviations of the injected action noise (zero: clean expert).

    Attributes:
        wrist_pos: wrist translation [m].
        wrist_rot: wrist rotation [rad].
        fingers: finger joint targets [rad].
    """

    wrist_pos: float = 0.0
    wrist_rot: float = 0.0
    fingers: float = 0.0

    def sigma(self, action_dim: int) -> np.ndarray:
        """Per-dimension standard deviation of a ``(p, r, q)`` action.  # (action_dim,)"""
        if min(self) < 0 or not np.all(np.isfinite(self)):
            raise SkillError(
                f"noise standard deviations must be finite and >= 0, got {tuple(self)}"
            )
        out = np.full(action_dim, self.fingers, dtype=np.float64)
        out[:3], out[3:6] = self.wrist_pos, self.wrist_rot
        return out


class Episode(NamedTuple):
    """One recorded rollout (T control steps).

    Attributes:
        obs: observation before each step.  # (T, obs_dim)
        labels: the expert's clean action at each step (the training target).  # (T, A)
        executed: the action applied (label + noise, clipped).  # (T, A)
        progress: dense progress after each step.  # (T,)
        success: the skill's success test at the end.
        failure_reason: ``""`` on success.
        cpu_s: process CPU seconds of the rollout.
    """

    obs: np.ndarray
    labels: np.ndarray
    executed: np.ndarray
    progress: np.ndarray
    success: bool
    failure_reason: str
    cpu_s: float


CLEAN = Noise()
"""No noise: the clean expert."""


def rollout(env: SkillEnv, expert: Expert, seed: int, noise: Noise = CLEAN) -> Episode:
    """Run ``expert`` on ``env`` from the episode of ``seed`` until success or timeout.

    Args:
        env: the skill environment (reset here).
        expert: its scripted expert (reset here).
        seed: episode seed.
        noise: injected noise (DART); the default records the clean expert.

    Returns:
        The episode.
    """
    pose_rng, noise_rng = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2))
    start = time.process_time()
    obs = env.reset(pose_rng)
    expert.reset(env)
    sigma = noise.sigma(env.action_dim)
    lo, hi = env.scene.action_range()
    rows_obs, rows_lab, rows_exe, rows_prog = [], [], [], []
    for _ in range(env.max_steps):
        label = np.asarray(expert.act(env), dtype=np.float64)
        executed = np.clip(label + sigma * noise_rng.standard_normal(env.action_dim), lo, hi)
        rows_obs.append(obs)
        rows_lab.append(label)
        rows_exe.append(executed)
        obs = env.step(executed)
        rows_prog.append(env.progress())
        if env.success():
            break
    return Episode(
        obs=np.asarray(rows_obs),
        labels=np.asarray(rows_lab),
        executed=np.asarray(rows_exe),
        progress=np.asarray(rows_prog),
        success=bool(env.success()),
        failure_reason=env.failure_reason(),
        cpu_s=time.process_time() - start,
    )
