"""PPO for the residual policies: rsl-rl-lib's ``OnPolicyRunner`` and ``PPO`` on a
:class:`~stages.compose.protocol.ResidualEnv`.

Nothing of PPO is written here. This module is the glue rsl-rl expects from a user:

- :class:`RslVecEnv`, rsl-rl's ``VecEnv`` over a numpy ``ResidualEnv``: observations as a
  ``TensorDict`` with one group ``policy`` (actor and critic both read it), rewards, ``dones =
  terminated | truncated`` and ``extras["time_outs"] = truncated & ~terminated``. rsl-rl
  bootstraps a time-out with ``gamma * V(s_t)`` of the step's *own* observation
  (``PPO.process_env_step``), not with ``V(final_obs)``: the library has no hook for the
  final observation, so ``info["final_obs"]`` goes unused (the approximation the library
  makes for Isaac Lab and mjlab alike). ``extras["log"]`` carries the episodes' success and
  the reward terms, which rsl-rl's logger averages per iteration.
- :class:`PPOParams`, the typed settings, mapped onto rsl-rl's train-config dict by
  :func:`rsl_config`.
- :func:`train`: ``runner.learn`` in chunks of ``checkpoint_every`` iterations, a checkpoint
  after each (:mod:`stages.compose.ppo_log`): rsl-rl's own ``runner.save`` dict plus what it
  leaves out (the torch RNG, the environment's state, the logger's episode buffers, the curve
  rows), so a run killed at any point resumes from its last checkpoint and ends bit-identical
  to an uninterrupted one (tests/stages/compose/test_ppo.py).

Determinism: the seed sets torch's generator (network initialization, action sampling,
minibatch order) and the environment's reset; ``threads`` pins torch's intra-op threads, so a
run does not depend on the machine's core count.
"""

from __future__ import annotations

import contextlib
import io
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from rsl_rl.env import VecEnv
from rsl_rl.runners import OnPolicyRunner
from tensordict import TensorDict

from stages.compose.ppo_log import (
    WRITER_CLASS,
    load_checkpoint,
    save_checkpoint,
    write_curves,
)
from stages.compose.ppo_params import PPOConfigError, PPOParams
from stages.compose.protocol import ResidualEnv

__all__ = [
    "OBS_GROUP",
    "PPOConfigError",
    "PPOParams",
    "RslVecEnv",
    "TrainResult",
    "rsl_config",
    "train",
]

OBS_GROUP = "policy"
"""The one observation group the adapter exposes (actor and critic read it)."""


def actor_config(p: PPOParams) -> dict[str, Any]:
    """rsl-rl's ``actor`` entry: an MLP with a state-independent Gaussian head."""
    return {
        "class_name": "MLPModel",
        "hidden_dims": list(p.hidden_dims),
        "activation": p.activation,
        "obs_normalization": p.obs_normalization,
        "distribution_cfg": {
            "class_name": "GaussianDistribution",
            "init_std": p.init_std,
            "std_type": "scalar",
        },
    }


def rsl_config(p: PPOParams) -> dict[str, Any]:
    """The train-config dict ``OnPolicyRunner`` reads."""
    return {
        "num_steps_per_env": p.num_steps_per_env,
        "save_interval": 10**9,  # the runner's own model_<it>.pt: only at it 0 and chunk ends
        "obs_groups": {"actor": [OBS_GROUP], "critic": [OBS_GROUP]},
        "check_for_nan": True,
        "logger": {"class_name": WRITER_CLASS},
        "algorithm": {
            "class_name": "PPO",
            "num_learning_epochs": p.num_learning_epochs,
            "num_mini_batches": p.num_mini_batches,
            "clip_param": p.clip_param,
            "gamma": p.gamma,
            "lam": p.lam,
            "value_loss_coef": p.value_loss_coef,
            "entropy_coef": p.entropy_coef,
            "learning_rate": p.learning_rate,
            "max_grad_norm": p.max_grad_norm,
            "schedule": p.schedule,
            "desired_kl": p.desired_kl,
            "use_clipped_value_loss": True,
        },
        "actor": actor_config(p),
        "critic": {
            "class_name": "MLPModel",
            "hidden_dims": list(p.hidden_dims),
            "activation": p.activation,
            "obs_normalization": p.obs_normalization,
        },
    }


def _obs(obs: np.ndarray) -> TensorDict:
    x = torch.from_numpy(np.ascontiguousarray(obs, dtype=np.float32))
    return TensorDict({OBS_GROUP: x}, batch_size=[x.shape[0]])


class RslVecEnv(VecEnv):
    """rsl-rl's ``VecEnv`` over a numpy :class:`ResidualEnv` (CPU tensors)."""

    def __init__(self, env: ResidualEnv, seed: int):
        self.env = env
        self.num_envs = int(env.num_envs)
        self.num_actions = int(env.act_dim)
        self.max_episode_length = int(env.max_episode_steps)
        self.device = "cpu"
        self.cfg = {"obs_dim": int(env.obs_dim), "act_dim": self.num_actions}
        self._obs = np.asarray(env.reset(int(seed)), dtype=np.float32)
        self.episode_length_buf = torch.zeros(self.num_envs, dtype=torch.long)

    def get_observations(self) -> TensorDict:
        return _obs(self._obs)

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        res = self.env.step(np.clip(actions.detach().cpu().numpy(), -1.0, 1.0))
        self._obs = np.asarray(res.obs, dtype=np.float32)
        terminated = np.asarray(res.terminated, dtype=bool)
        truncated = np.asarray(res.truncated, dtype=bool)
        done = terminated | truncated
        self.episode_length_buf += 1
        self.episode_length_buf[torch.from_numpy(done)] = 0
        log: dict[str, torch.Tensor] = {}
        if "success" in res.info:
            ended = np.asarray(res.info["success"], dtype=np.float32)[done]
            log["/episode/success"] = torch.from_numpy(ended)
        for key, value in res.info.items():
            if key.startswith("reward/"):
                log[f"/{key}"] = torch.tensor(float(np.mean(value)))
        extras = {
            "time_outs": torch.from_numpy(truncated & ~terminated),
            "log": log,
        }
        reward = torch.from_numpy(np.asarray(res.reward, dtype=np.float32))
        return self.get_observations(), reward, torch.from_numpy(done.astype(np.uint8)), extras

    # the resume state: the environment (its own get_state/set_state if it has them, else the
    # object itself, pickled by torch.save) and the current observation
    def get_state(self) -> dict[str, Any]:
        getter = getattr(self.env, "get_state", None)
        env_state = getter() if callable(getter) else self.env
        return {"env": env_state, "obs": self._obs.copy(), "len": self.episode_length_buf.clone()}

    def set_state(self, state: dict[str, Any]) -> None:
        setter = getattr(self.env, "set_state", None)
        if callable(setter):
            setter(state["env"])
        else:
            self.env = state["env"]
        self._obs = np.asarray(state["obs"], dtype=np.float32)
        self.episode_length_buf = state["len"].clone()


@dataclass(frozen=True)
class TrainResult:
    """A finished (or paused) training run.

    Attributes:
        actor_state: the actor's state dict (rsl-rl ``MLPModel``: normalizer, MLP, std).
        rows: one dict per iteration (the learning curves, deterministic values only).
        iterations: iterations done.
        resumed_from: the iteration the run resumed at (0: a fresh start).
        wall_s, cpu_s: this process's time spent in training (not part of any result).
        obs_dim, act_dim: the environment's sizes (the residual's input and output).
    """

    actor_state: dict[str, torch.Tensor]
    rows: list[dict[str, float]]
    iterations: int
    resumed_from: int
    wall_s: float
    cpu_s: float
    obs_dim: int
    act_dim: int


def train(
    make_env: Callable[[], ResidualEnv],
    params: PPOParams,
    seed: int,
    run_dir: Path,
    *,
    until: int | None = None,
    quiet: bool = True,
) -> TrainResult:
    """Trains (or resumes) one residual with rsl-rl's PPO.

    Args:
        make_env: builds the environment (called once).
        params: PPO settings.
        seed: torch's seed and the environment's reset seed.
        run_dir: the run's scratch directory: ``checkpoint.pt`` (resumed from when present) and
            rsl-rl's own log directory ``rsl_rl/``.
        until: stop after this many iterations (a checkpoint there); None: ``params.iterations``.
        quiet: swallow rsl-rl's per-iteration console print.
    """
    wall0, cpu0 = time.perf_counter(), time.process_time()
    torch.set_num_threads(params.threads)
    torch.manual_seed(int(seed) & 0xFFFFFFFF)
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    sink = io.StringIO()
    with contextlib.redirect_stdout(sink) if quiet else contextlib.nullcontext():
        vec = RslVecEnv(make_env(), seed)
        runner = OnPolicyRunner(vec, rsl_config(params), log_dir=str(run_dir / "rsl_rl"))
    # rsl-rl writes a git diff of the repository around its own install into the log dir (here:
    # whatever checkout holds the virtualenv): not part of a run, and not deterministic
    runner.logger.git_status_repos.clear()
    rows: list[dict[str, float]] = []
    done = 0
    ckpt = run_dir / "checkpoint.pt"
    if ckpt.is_file():
        done, rows = load_checkpoint(ckpt, runner, vec)
    resumed_from = done
    stop = params.iterations if until is None else min(until, params.iterations)
    while done < stop:
        n = min(params.checkpoint_every, stop - done)
        with contextlib.redirect_stdout(sink) if quiet else contextlib.nullcontext():
            runner.learn(num_learning_iterations=n)
        sink.seek(0)
        sink.truncate()
        rows += runner.logger.writer.take_rows(params.steps_per_iteration)
        done += n
        # rsl-rl leaves current_learning_iteration at the last iteration run, so a second
        # learn() would repeat its number: count the iterations done instead
        runner.current_learning_iteration = done
        if done < params.iterations:  # the finished run needs none: its result is the output
            save_checkpoint(ckpt, runner, vec, done, rows)
    actor = {k: v.detach().clone() for k, v in runner.alg.get_policy().state_dict().items()}
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    env = vec.env
    return TrainResult(actor, rows, done, resumed_from, wall, cpu, env.obs_dim, env.act_dim)


def finish(result: TrainResult, out_dir: Path) -> None:
    """Writes a run's learning curves (CSV and a TensorBoard event file) under ``out_dir``."""
    write_curves(result.rows, out_dir)
