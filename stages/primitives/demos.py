"""Rollouts of any skill environment: expert demonstrations with DART-style noise injection,
and evaluation rollouts of a controller (an expert or a frozen base policy).

DART (Laskey et al., 2017): the executed action is the expert's clean action plus Gaussian
noise, ``a_exec = a_expert + eps``, ``eps ~ N(0, diag(sigma^2))``, while the clean action is
the label; the demonstrations then visit the states a slightly wrong learner drifts into, each
labelled with the expert's correction. ``sigma`` is per action dimension (wrist translation,
wrist rotation, finger joints: :func:`dart_sigma`). The noise is correlated in time (an AR(1)
process, ``eps_t = rho eps_{t-1} + sqrt(1 - rho^2) sigma n_t``, stationary std ``sigma``): a
position-servoed hand filters white noise of one control step away, so only noise that lasts
moves the state off the expert's path.

An episode ends when the skill's success has lasted ``hold_steps`` control steps (held), at
``env.max_steps``, or when the simulation becomes non-finite. Time to success is the start of
the held streak. A demonstration may go on for a ``tail`` of steps past the held success (the
expert keeps control; success and time to success are those of the held streak): without it a
demonstration never shows the states after success, which a policy that succeeds later than
the expert reaches with nothing to imitate.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from scipy.special import ndtri

from stages.primitives.skill import BasePolicy, Expert, SkillEnv

__all__ = [
    "Episode",
    "dagger_episode",
    "dart_sigma",
    "expert_episode",
    "policy_episode",
    "rollout",
    "wilson",
]


class Episode(NamedTuple):
    """One rollout.

    Attributes:
        obs: observation before every step, then the last one.  # (T + 1, obs_dim)
        executed: actions applied (labels plus noise for demonstrations).  # (T, action_dim)
        labels: clean controller actions.  # (T, action_dim)
        success: whether success lasted ``hold_steps`` steps.
        steps: control steps run (T).
        time_to_success: seconds to the start of the held streak (nan if not held).
        failure_reason: the environment's reason at the end ("" on success).
        progress: the environment's progress at the end.
    """

    obs: np.ndarray
    executed: np.ndarray
    labels: np.ndarray
    success: bool
    steps: int
    time_to_success: float
    failure_reason: str
    progress: float


def dart_sigma(action_dim: int, wrist_pos: float, wrist_rot: float, joints: float) -> np.ndarray:
    """Per-dimension noise std of a ``(p, r, q)`` action.  # (action_dim,)"""
    sigma = np.full(action_dim, float(joints))
    sigma[:3], sigma[3:6] = wrist_pos, wrist_rot
    return sigma


def rollout(
    env: SkillEnv,
    rng: np.random.Generator,
    act: Callable[[np.ndarray], np.ndarray],
    *,
    sigma: np.ndarray | None = None,
    noise_rng: np.random.Generator | None = None,
    rho: float = 0.0,
    hold_steps: int | None = None,
    on_reset: Callable[[], None] | None = None,
    tail: int = 0,
    apply: Callable[[np.ndarray], np.ndarray] | None = None,
) -> Episode:
    """Run one episode of ``env`` (reset with ``rng``) under a controller.

    Args:
        env: the skill environment.
        rng: the episode's generator (the environment's randomization).
        act: the controller: the observation history so far (oldest first) -> clean action.
        sigma: DART noise std per action dimension (None: no noise).
        noise_rng: the noise's generator (needed with ``sigma``).
        rho: the noise's correlation from one step to the next, in [0, 1).
        hold_steps: steps success must last; ``env.hold_steps`` or 10 if None.
        on_reset: called right after the reset (the controller plans its episode).
        tail: control steps run past the held success (at most up to ``env.max_steps``).
        apply: another controller whose action is executed (the same history), while ``act``
            still labels every state (DAgger: the policy drives, the expert labels); None:
            ``act``'s own action (plus the noise) is executed.
    """
    hold = int(hold_steps if hold_steps is not None else getattr(env, "hold_steps", 10))
    obs = [env.reset(rng)]
    if on_reset is not None:
        on_reset()
    executed, labels = [], []
    streak, start, held_at = 0, -1, -1
    eps = np.zeros(env.action_dim)
    for t in range(env.max_steps):
        if held_at >= 0 and t >= held_at + tail:
            break
        history = np.asarray(obs)
        label = np.asarray(act(history), dtype=np.float64)
        action = label if apply is None else np.asarray(apply(history), dtype=np.float64)
        if sigma is not None:
            fresh = noise_rng.normal(0.0, 1.0, label.shape) * sigma
            eps = rho * eps + np.sqrt(1.0 - rho * rho) * fresh if t else fresh
            action = label + eps
        obs.append(env.step(action))
        executed.append(action)
        labels.append(label)
        if not np.all(np.isfinite(obs[-1])):
            break
        if held_at >= 0:
            continue
        if env.success():
            start = t + 1 if streak == 0 else start
            streak += 1
            if streak >= hold:
                held_at = t + 1
        else:
            streak = 0
    held = held_at >= 0
    a_dim = env.action_dim
    return Episode(
        np.asarray(obs),
        np.asarray(executed).reshape(-1, a_dim),
        np.asarray(labels).reshape(-1, a_dim),
        held,
        len(labels),
        start * env.control_dt if held else float("nan"),
        "" if held else (env.failure_reason() or "not_held"),
        float(env.progress()),
    )


def expert_episode(
    env: SkillEnv,
    expert: Expert,
    rng: np.random.Generator,
    sigma: np.ndarray | None = None,
    noise_rng: np.random.Generator | None = None,
    rho: float = 0.0,
    tail: int = 0,
) -> Episode:
    """A (noisy) demonstration of ``expert``: executed = clean + noise, labels = clean; it goes
    on ``tail`` steps past a held success."""
    return rollout(
        env,
        rng,
        lambda _obs: expert.act(env),
        sigma=sigma,
        noise_rng=noise_rng,
        rho=rho,
        on_reset=lambda: expert.reset(env),
        tail=tail,
    )


def _policy_controller(policy: BasePolicy) -> Callable[[np.ndarray], np.ndarray]:
    """The policy on its last ``history`` observations (the first repeated until there are
    enough)."""

    def act(obs: np.ndarray) -> np.ndarray:
        window = obs[-policy.history :]
        if len(window) < policy.history:
            pad = np.repeat(window[:1], policy.history - len(window), axis=0)
            window = np.concatenate([pad, window])
        return policy.act(window)

    return act


def policy_episode(env: SkillEnv, policy: BasePolicy, rng: np.random.Generator) -> Episode:
    """An evaluation rollout of a frozen base policy on its last ``history`` observations
    (the first repeated until there are enough)."""
    return rollout(env, rng, _policy_controller(policy), on_reset=policy.reset)


def dagger_episode(
    env: SkillEnv, expert: Expert, policy: BasePolicy, rng: np.random.Generator
) -> Episode:
    """A DAgger rollout (Ross et al., 2011): the policy drives (``executed``), the expert
    labels every state the policy visits (``labels``), its plan following the episode as in
    a demonstration; success and failure are the policy's."""

    def on_reset() -> None:
        expert.reset(env)
        policy.reset()

    return rollout(
        env,
        rng,
        lambda _obs: expert.act(env),
        on_reset=on_reset,
        apply=_policy_controller(policy),
    )


def wilson(successes: int, n: int) -> tuple[float, float]:
    """The Wilson score 95 % interval of a success rate (0, 0 for n = 0): the value of SciPy's
    ``binomtest(k, n).proportion_ci(0.95, method="wilson")`` to the bit
    (tests/stages/primitives/test_demos.py), without importing scipy.stats (~1 s)."""
    if n == 0:
        return 0.0, 0.0
    k, n = int(successes), int(n)
    z = ndtri(0.975)  # a numpy float, as in SciPy's arithmetic
    p = k / n
    denom = 2 * (n + z**2)
    centre = (2 * n * p + z**2) / denom
    delta = z / denom * math.sqrt(4 * n * p * (1 - p) + z**2)
    return float(0.0 if k == 0 else centre - delta), float(1.0 if k == n else centre + delta)
