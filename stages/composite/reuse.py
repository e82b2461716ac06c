"""The Task-A phase run once per rollout and restored for every row, on top of the compose
runtime (:func:`stages.compose.runtime.run_composite`).

A composite rollout's Task-A phase (the frozen Task-A policy from its own episode start until
held) is the same for every row and every Task B of that Task A: its seeds come first from
``item_rng(seed, g)``, the fixture stays parked, and the row's switches only act after it. The
runtime runs it inside every call; here :func:`task_a_phase` runs it once per rollout, stores
the skill scene's state at the held step (``mj_getState`` of the full integration state,
restored with ``mj_setState``: exact) with the last commanded action (the runtime's ``q_hold``)
and the seeds of the later stages, and :func:`run_rows` runs the transition and concurrent
stages of one row from those starts. Both run the runtime's own slot loop
(:mod:`stages.compose.slots`, through the compose reader): :func:`task_a_phase` its Task-A
step, :func:`run_rows` its :class:`~stages.compose.slots.HeldSlots` with a ``fill`` hook that
restores the next stored phase instead of running Task A, so the steps, their order and the
record are the runtime's by construction. The residual policies are applied row by row
(:class:`RowWise`), so a record depends on no other rollout; every record equals the runtime's
own at ``num_envs=1`` (tests/stages/composite/test_reuse.py checks it row by row).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import NamedTuple

import mujoco
import numpy as np
import torch

from stages.compose.reader import (
    CompositeVecEnv,
    HeldSlots,
    Method,
    PairWorld,
    ResidualBounds,
    Slot,
    rollout_seeds,
    row_method,
    step_task_a,
)
from stages.primitives.reader import BatchedFlowPolicy, SkillError, SkillItem, make_env

__all__ = ["STATE_SPEC", "RowWise", "TaskAStart", "run_rows", "task_a_phase"]

BOUNDS = ResidualBounds()
"""The runtime's default residual bounds."""

STATE_SPEC = mujoco.mjtState.mjSTATE_INTEGRATION
"""The state stored at the held step: everything ``mj_step`` reads (exact restore)."""


class TaskAStart(NamedTuple):
    """One rollout's Task-A phase.

    Attributes:
        g: the global rollout index (its seeds: ``item_rng(seed, g)``).
        init_ok: Task A was held before its time limit.
        a_steps: control steps of the phase.
        state: the skill scene's integration state at the held step (None: init failed).
        last_action: the last commanded action (``q_hold`` before clipping).
        seed_b: the Task-B policy's sampler seed.
        seed_pose: the seed of the rollout's fixture pose (drawn per Task B's fixture).
    """

    g: int
    init_ok: bool
    a_steps: int
    state: np.ndarray | None
    last_action: np.ndarray | None
    seed_b: int
    seed_pose: int


def task_a_phase(
    world: PairWorld, indices: Sequence[int], seed: int, primitives_cfg, num_envs: int = 16
) -> list[TaskAStart]:
    """The Task-A phase of every rollout index, batched as the runtime batches it."""
    if world.policy_a is None:
        raise SkillError("task_a_phase needs the pair's base policies (load_pair with primitives)")
    torch.set_num_threads(int(getattr(primitives_cfg, "threads", 1)))
    n = max(1, min(int(num_envs), len(indices)))
    pol = BatchedFlowPolicy(world.policy_a, n)
    item = SkillItem(world.task_a, world.scene_cfg, world.object_dir, world.library.reference)
    envs = [make_env(primitives_cfg, item) for _ in range(n)]
    queue = list(indices)[::-1]
    slots: list[Slot | None] = [None] * n
    out: dict[int, TaskAStart] = {}

    def start(i: int) -> None:
        g = queue.pop()
        s_env, s_a, s_b, s_pose = rollout_seeds(seed, g)
        obs = envs[i].reset(np.random.default_rng(s_env))
        pol.reset(i, s_a)
        slots[i] = Slot(g, "a", envs[i], [obs], seed_b=s_b, seed_pose=s_pose)

    def finish(i: int, ok: bool, action: np.ndarray) -> None:
        s, env = slots[i], envs[i]
        state = None
        if ok:
            state = np.empty(mujoco.mj_stateSize(env.scene.model, STATE_SPEC))
            mujoco.mj_getState(env.scene.model, env.data, state, STATE_SPEC)
        out[s.g] = TaskAStart(s.g, ok, s.a_steps, state, np.array(action), s.seed_b, s.seed_pose)
        slots[i] = None
        if queue:
            start(i)

    for i in range(n):
        if queue:
            start(i)
    while any(s is not None for s in slots):
        rows = [i for i, s in enumerate(slots) if s is not None]
        for i, act in step_task_a(pol, slots, rows):
            if envs[i].held:
                finish(i, True, act)
            elif envs[i].done:
                finish(i, False, act)
    return [out[g] for g in indices]


class RowWise:
    """A residual policy acting on one observation at a time: a batched matrix product takes
    other float32 kernels than a batch-1 one (last-bit differences that grow over a rollout),
    so a rollout's record would depend on which other rollouts share its step. Row by row it
    depends on nothing else (and equals the runtime's at ``num_envs=1``)."""

    def __init__(self, policy):
        self.policy = policy
        self.obs_dim, self.act_dim = policy.obs_dim, policy.act_dim

    def act(self, obs: np.ndarray) -> np.ndarray:
        return np.concatenate(
            [np.asarray(self.policy.act(obs[k : k + 1])) for k in range(len(obs))]
        )


def run_rows(
    world: PairWorld,
    method: str | Method,
    starts: Sequence[TaskAStart],
    seed: int,
    primitives_cfg,
    *,
    stabilizer=None,
    b_residual=None,
    num_envs: int = 16,
    transition_steps: int = 25,
    task_b_max_steps: int | None = None,
    bounds: ResidualBounds = BOUNDS,
    stabilizer_mask: str | None = None,
    residual_mask: str | None = None,
    task_b_view: str = "measured",
    recorders: Mapping[int, Callable] | None = None,
) -> list[dict]:
    """One row's records from stored Task-A phases: ``run_composite``'s records of the same
    rollout indices (its module docstring has the stages and the record's keys).

    ``recorders``: rollout index -> a callable ``(data, phase, task_a, task_b, a_a, a_b)``
    (:class:`stages.composite.recording.OwnershipRecorder`) called after every control step of
    that rollout's transition and concurrent stages with the dimensions each side writes.
    """
    m = row_method(method, stabilizer, b_residual)
    torch.set_num_threads(int(getattr(primitives_cfg, "threads", 1)))
    recorders = dict(recorders or {})

    def log(rows: Sequence[int], phase: str, acts: np.ndarray) -> None:
        for k, i in enumerate(rows):
            rec = recorders.get(run.slots[i].g)
            if rec is not None:
                a, b = owners[phase]
                rec(run.pool.datas[i], phase, a, b, acts[k], acts[k])

    run = HeldSlots(
        world,
        m,
        max(1, min(int(num_envs), len(starts))),
        seed,
        primitives_cfg.env.control_dt,
        stabilizer=None if stabilizer is None else RowWise(stabilizer),
        b_residual=None if b_residual is None else RowWise(b_residual),
        transition_steps=transition_steps,
        task_b_max_steps=task_b_max_steps,
        bounds=bounds,
        stabilizer_mask=stabilizer_mask,
        residual_mask=residual_mask,
        task_b_view=task_b_view,
        on_step=log if recorders else None,
    )
    owners = _owners(run.pool, m)
    item = SkillItem(world.task_a, world.scene_cfg, world.object_dir, world.library.reference)
    skill = make_env(primitives_cfg, item)
    queue = list(starts)[::-1]

    def start(i: int) -> None:
        """The next stored phase held into slot ``i`` (an init failure is recorded at once)."""
        while queue:
            st = queue.pop()
            s = Slot(st.g, "", a_steps=st.a_steps, seed_b=st.seed_b, seed_pose=st.seed_pose)
            if not st.init_ok:
                run.records[st.g] = run.record(s, "init_fail")
                continue
            mujoco.mj_setState(skill.scene.model, skill.data, st.state, STATE_SPEC)
            run.slots[i] = s
            run.hold(i, skill.data, st.last_action)
            return

    records = run.run(start)
    return [records[st.g] for st in starts]


def _owners(pool: CompositeVecEnv, m: Method) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per stage, the dimensions (Task A's, Task B's) each side writes under the row's switches
    (the runtime's :func:`~stages.compose.runtime.compose_actions` and transition)."""
    n = len(pool.m_a)
    fingers = np.arange(n) >= 6
    if m.masked == "mask":
        return {p: (pool.m_a, pool.m_b) for p in ("transition", "concurrent")}
    if m.masked == "blend":  # every finger from both sides, the wrist Task B's
        return {p: (fingers, np.ones(n, dtype=bool)) for p in ("transition", "concurrent")}
    # no masks: Task A's q_hold on every finger during the transition, then Task B alone
    return {
        "transition": (fingers, ~fingers),
        "concurrent": (np.zeros(n, dtype=bool), np.ones(n, dtype=bool)),
    }
