"""A tiny numpy :class:`~stages.compose.protocol.ResidualEnv` for the learner's tests.

Each episode draws a target ``t`` in ``[-0.6, 0.6]^act_dim`` (shown in the observation with
the episode's phase); the reward is ``-|t - u|^2`` for the clipped residual ``u``, success is
``|t - u|^2 < 0.05`` on the last step. Episodes last ``max_episode_steps`` (truncated), or end
early (terminated) when the error exceeds 2.5. The optimum (``u = t``) is reachable inside
``[-1, 1]``, so PPO's return must rise from the random start.
"""

from __future__ import annotations

import numpy as np

from stages.compose.protocol import StepResult


class TargetEnv:
    def __init__(self, num_envs: int = 16, act_dim: int = 2, max_episode_steps: int = 8):
        self.num_envs, self.act_dim, self.max_episode_steps = num_envs, act_dim, max_episode_steps
        self.obs_dim = act_dim + 1
        self.steps_taken = 0

    def _draw(self, rows: np.ndarray) -> None:
        self.target[rows] = self.rng.uniform(-0.6, 0.6, (int(rows.sum()), self.act_dim))
        self.t[rows] = 0

    def _obs(self) -> np.ndarray:
        phase = (self.t / self.max_episode_steps)[:, None]
        return np.concatenate([self.target, phase], axis=1).astype(np.float32)

    def reset(self, seed: int) -> np.ndarray:
        self.rng = np.random.default_rng(seed)
        self.target = np.zeros((self.num_envs, self.act_dim))
        self.t = np.zeros(self.num_envs, dtype=int)
        self._draw(np.ones(self.num_envs, bool))
        return self._obs()

    def step(self, action: np.ndarray) -> StepResult:
        self.steps_taken += 1
        u = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        err = ((self.target - u) ** 2).sum(axis=1)
        self.t += 1
        terminated = err > 2.5
        truncated = (self.t >= self.max_episode_steps) & ~terminated
        done = terminated | truncated
        success = done & (err < 0.05)
        final = self._obs()
        self._draw(done)
        info = {"success": success, "final_obs": final, "reward/error": -err.astype(np.float32)}
        return StepResult(self._obs(), -err.astype(np.float32), terminated, truncated, info)


class Interrupted(RuntimeError):
    """Stands for the kill of a training process."""


class KilledEnv(TargetEnv):
    """A TargetEnv whose process "dies" after ``kill_at`` steps (a mid-iteration kill)."""

    def __init__(self, kill_at: int, **kw):
        super().__init__(**kw)
        self.kill_at = kill_at

    def step(self, action: np.ndarray) -> StepResult:
        if self.steps_taken >= self.kill_at:
            raise Interrupted(f"killed after {self.steps_taken} steps")
        return super().step(action)

    def get_state(self) -> dict:
        return {
            "rng": self.rng.bit_generator.state,
            "target": self.target.copy(),
            "t": self.t.copy(),
            "steps_taken": self.steps_taken,
        }

    def set_state(self, state: dict) -> None:
        self.rng.bit_generator.state = state["rng"]
        self.target, self.t = state["target"].copy(), state["t"].copy()
        self.steps_taken = state["steps_taken"]
