"""Record an environment pool's ``mj_step`` calls and replay them bare (the physical limit of
the same work; ``benchmarks.compose_env``).

:class:`Recorder` wraps a :class:`~stages.compose.vec_env.CompositeVecEnv`'s ``step``: it counts
the physics steps and, while ``on``, keeps each call's per-environment fixture pose and state
before and after (``mj_getState``, ``mjSTATE_INTEGRATION``: positions, velocities, controls,
applied forces, warm start). :func:`replay` sets each recorded state on a spare model and data
pair and repeats the same ``mj_step``, timing the steps alone, and counts the replayed steps that
differ from the recorded ones (0: the replay did the environment's physics, nothing else).
:class:`Case` times control steps of an environment (recorded) and then their replay.
"""

from __future__ import annotations

import copy
import time

import mujoco
import numpy as np

_SPEC = mujoco.mjtState.mjSTATE_INTEGRATION


class Recorder:
    """Wrap an environment's ``pool.step``: count its physics steps and, while ``on``, keep
    every call's per-environment (index, fixture pose, state before, state after)."""

    def __init__(self, env):
        self.pool, self.step, self.n, self.on, self.log = env.pool, env.pool.step, 0, False, []
        self.size = mujoco.mj_stateSize(self.pool.models[0], _SPEC)
        self.root = self.pool.cs.fixture_root
        env.pool.step = self

    def _state(self, i: int) -> np.ndarray:
        out = np.empty(self.size)
        mujoco.mj_getState(self.pool.models[i], self.pool.datas[i], out, _SPEC)
        return out

    def __call__(self, rows) -> None:
        self.n += len(rows) * self.pool.n_sub
        if not self.on:
            self.step(rows)
            return
        before = [self._state(i) for i in rows]
        self.step(rows)
        for i, b in zip(rows, before, strict=True):
            m = self.pool.models[i]
            pose = (m.body_pos[self.root].copy(), m.body_quat[self.root].copy())
            self.log.append((i, pose, b, self._state(i)))


def replay(pool, log) -> tuple[int, float, int]:
    """Replay ``log`` bare (module docstring): physics steps, CPU-s of the steps alone, and
    how many replayed steps differ from the recorded ones."""
    model = copy.copy(pool.models[0])
    data = mujoco.MjData(model)
    root, after, cpu, wrong = pool.cs.fixture_root, np.empty(len(log[0][2])), 0.0, 0
    for _, (pos, quat), before, want in log:
        model.body_pos[root], model.body_quat[root] = pos, quat
        mujoco.mj_setState(model, data, before, _SPEC)
        t0 = time.process_time()
        mujoco.mj_step(model, data, nstep=pool.n_sub)
        cpu += time.process_time() - t0
        mujoco.mj_getState(model, data, after, _SPEC)
        wrong += not np.array_equal(after, want)
    return len(log) * pool.n_sub, cpu, wrong


class Case:
    """One environment of the interleaved rounds: ``run`` times ``steps`` control steps of it
    (recorded), ``replay`` replays that recording bare."""

    def __init__(self, env):
        self.env, self.rec = env, Recorder(env)
        env.reset(0)
        self.zero = np.zeros((env.num_envs, env.act_dim))

    def run(self, steps: int) -> tuple[int, float]:
        self.rec.n, self.rec.log, self.rec.on = 0, [], True
        t0 = time.process_time()
        for _ in range(steps):
            self.env.step(self.zero)
        cpu = time.process_time() - t0
        self.rec.on = False
        return self.rec.n, cpu

    def replay(self) -> tuple[int, float, int]:
        return replay(self.env.pool, self.rec.log)
