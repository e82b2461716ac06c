"""The Task-A phase run once per rollout and restored for every row, on top of the compose
runtime (:func:`stages.compose.runtime.run_composite`).

A composite rollout's Task-A phase (the frozen Task-A policy from its own episode start until
held) is the same for every row and every Task B of that Task A: its seeds come first from
``item_rng(seed, g)``, the fixture stays parked, and the row's switches only act after it. The
runtime runs it inside every call; here :func:`task_a_phase` runs it once per rollout, stores
the skill scene's state at the held step (``mj_getState`` of the full integration state,
restored with ``mj_setState``: exact) with the last commanded action (the runtime's ``q_hold``)
and the seeds of the later stages, and :func:`run_rows` runs the transition and concurrent
stages of one row from those starts, the same steps in the same order as ``run_composite``
(they reuse its action synthesis, stabilizer and observation helpers), with the residual
policies applied row by row (:class:`RowWise`), so a record depends on no other rollout. Every
record equals the runtime's own at ``num_envs=1`` (tests/stages/composite/test_reuse.py checks
it row by row); the runtime has no entry point that starts from a held state, hence this
module.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import NamedTuple

import mujoco
import numpy as np
import torch

from pipeline.registry import item_rng
from stages.compose.reader import (
    CompositeVecEnv,
    Method,
    PairWorld,
    ResidualBounds,
    check_dims,
    composite_success,
    concurrent_actions,
    get_method,
    residual_dims,
    stabilizer_joints,
    task_b_obs,
    touch_label,
    transition_actions,
    window,
)
from stages.primitives.reader import (
    SKILL_FIXTURES,
    BatchedFlowPolicy,
    SkillError,
    SkillItem,
    make_env,
)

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
    slots: list[dict | None] = [None] * n
    out: dict[int, TaskAStart] = {}

    def start(i: int) -> None:
        g = queue.pop()
        s_env, s_a, s_b, s_pose = (int(x) for x in item_rng(seed, g).integers(0, 2**62, 4))
        obs = envs[i].reset(np.random.default_rng(s_env))
        pol.reset(i, s_a)
        slots[i] = {"g": g, "hist": [obs], "steps": 0, "seed_b": s_b, "seed_pose": s_pose}

    def finish(i: int, ok: bool, action: np.ndarray) -> None:
        s, env = slots[i], envs[i]
        state = None
        if ok:
            state = np.empty(mujoco.mj_stateSize(env.scene.model, STATE_SPEC))
            mujoco.mj_getState(env.scene.model, env.data, state, STATE_SPEC)
        out[s["g"]] = TaskAStart(
            s["g"], ok, s["steps"], state, np.array(action), s["seed_b"], s["seed_pose"]
        )
        slots[i] = None
        if queue:
            start(i)

    for i in range(n):
        if queue:
            start(i)
    while any(s is not None for s in slots):
        rows = [i for i, s in enumerate(slots) if s is not None]
        hist = np.stack([window(slots[i]["hist"], pol.history) for i in rows])
        acts = pol.act(hist, rows)
        for k, i in enumerate(rows):
            s, env = slots[i], envs[i]
            s["hist"].append(env.step(acts[k]))
            s["hist"] = s["hist"][-pol.history :]
            s["steps"] += 1
            if env.held:
                finish(i, True, acts[k])
            elif env.done:
                finish(i, False, acts[k])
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
    recorders: Mapping[int, Callable] | None = None,
) -> list[dict]:
    """One row's records from stored Task-A phases: ``run_composite``'s records of the same
    rollout indices (its module docstring has the stages and the record's keys).

    ``recorders``: rollout index -> a callable ``(data, phase, task_a, task_b, a_a, a_b)``
    (:class:`stages.composite.recording.OwnershipRecorder`) called after every control step of
    that rollout's transition and concurrent stages with the dimensions each side writes.
    """
    m = get_method(method) if isinstance(method, str) else method
    if m.stabilizer and stabilizer is None:
        raise SkillError(f"method {m.name} needs a Task-A stabilizer (none given)")
    if m.b_residual and b_residual is None:
        raise SkillError(f"method {m.name} needs a Task-B residual (none given)")
    torch.set_num_threads(int(getattr(primitives_cfg, "threads", 1)))
    stabilizer = None if stabilizer is None else RowWise(stabilizer)
    b_residual = None if b_residual is None else RowWise(b_residual)
    n = max(1, min(int(num_envs), len(starts)))
    pool = CompositeVecEnv(world, n, primitives_cfg.env.control_dt, m.finger_mask or None)
    a_joints = stabilizer_joints(pool, stabilizer_mask)
    b_dims = residual_dims(pool, m.b_residual or "masked", residual_mask)
    check_dims(m, pool, stabilizer, b_residual, len(a_joints), len(b_dims))
    b_max = int(task_b_max_steps or SKILL_FIXTURES[world.task_b][1])
    pol_b = BatchedFlowPolicy(world.policy_b, n)
    item = SkillItem(world.task_a, world.scene_cfg, world.object_dir, world.library.reference)
    skill = make_env(primitives_cfg, item)
    prev_ua = np.zeros((n, len(a_joints)))
    prev_ub = np.zeros((n, len(b_dims)))
    base = np.zeros((n, len(pool.m_a)))
    records: dict[int, dict] = {}
    poses = world.scene.fixture.poses
    queue = [s for s in starts][::-1]
    slots: list[dict | None] = [None] * n

    def record(s: dict, mode: str) -> dict:
        retained = s["init_ok"] and not s["dropped"] and s["transition_ok"]
        return {
            "pair": f"{world.task_a}__{world.task_b}",
            "method": m.name,
            "seed": int(seed),
            "rollout": int(s["g"]),
            "init_ok": s["init_ok"],
            "transition_ok": s["transition_ok"],
            "retained_throughout": retained,
            "task_b_success": s["b_success"],
            "success": composite_success(retained, s["b_success"]),
            "failure_mode": mode,
            "steps": s["a_steps"] + s["tr_steps"] + s["b_steps"],
            "task_a_steps": s["a_steps"],
            "transition_steps": s["tr_steps"],
            "task_b_steps": s["b_steps"],
            "task_b_progress": s["progress"],
            "retained_fraction": s["kept"] / s["held"] if s["held"] else 0.0,
            "max_displacement": s["max_disp"],
            "object_touched": touch_label(s["touch"]),
            "finger_mask": pool.finger_mask if m.masked != "none" else "",
        }

    def blank(st: TaskAStart) -> dict:
        return {
            "g": st.g, "init_ok": st.init_ok, "transition_ok": False, "dropped": False,
            "b_success": False, "a_steps": st.a_steps, "tr_steps": 0, "b_steps": 0,
            "progress": 0.0, "held": 0, "kept": 0, "max_disp": float("nan"), "touch": 0, "t": 0,
            "stage": "", "pose": poses.sample(np.random.default_rng(st.seed_pose)),
            "seed_b": st.seed_b, "hist": None,
        }  # fmt: skip

    def begin_b(i: int) -> None:
        s = slots[i]
        s["stage"], s["t"] = "b", 0
        pol_b.reset(i, s["seed_b"])
        s["hist"] = [task_b_obs(pool.cs, pool.datas[i])]

    def start(i: int) -> None:
        while queue:
            st = queue.pop()
            s = blank(st)
            if not st.init_ok:
                records[st.g] = record(s, "init_fail")
                continue
            mujoco.mj_setState(skill.scene.model, skill.data, st.state, STATE_SPEC)
            pool.cs.copy_from_skill(skill.data, pool.models[i], pool.datas[i])
            pool.mark_held(i, np.clip(st.last_action, pool.lo, pool.hi))
            base[i] = pool.q_hold[i]  # what the stabilizer sees before any base action
            prev_ua[i] = 0.0
            prev_ub[i] = 0.0
            slots[i] = s
            if m.transition:
                pool.begin_transition(i)
                s["stage"], s["t"] = "transition", 0
            else:
                s["transition_ok"] = True
                pool.place_fixture(i, s["pose"])
                begin_b(i)
            return
        slots[i] = None

    def finish(i: int, mode: str) -> None:
        records[slots[i]["g"]] = record(slots[i], mode)
        start(i)

    def after_step(i: int) -> bool:
        s = slots[i]
        disp = pool.offsets(i)[0] if np.isfinite(pool.datas[i].qpos).all() else np.inf
        s["held"] += 1
        s["max_disp"] = disp if not np.isfinite(s["max_disp"]) else max(s["max_disp"], disp)
        s["touch"] |= pool.cs.object_touches(pool.datas[i])
        ok = pool.retained(i)
        s["kept"] += int(ok)
        return ok

    recorders = dict(recorders or {})
    owners = _owners(pool, m)

    def log(rows: Sequence[int], phase: str, acts: np.ndarray) -> None:
        for k, i in enumerate(rows):
            rec = recorders.get(slots[i]["g"])
            if rec is not None:
                a, b = owners[phase]
                rec(pool.datas[i], phase, a, b, acts[k], acts[k])

    for i in range(n):
        start(i)
    while any(s is not None for s in slots):
        rows = [i for i, s in enumerate(slots) if s is not None and s["stage"] == "transition"]
        if rows:
            fractions = [(slots[i]["t"] + 1) / transition_steps for i in rows]
            acts = transition_actions(
                pool, rows, fractions, m, stabilizer, prev_ua, base, bounds, a_joints
            )
            pool.apply(rows, acts)
            pool.step(rows)
            log(rows, "transition", acts)
            for i in rows:
                s = slots[i]
                s["t"] += 1
                s["tr_steps"] += 1
                if not after_step(i):
                    s["dropped"] = True
                    finish(i, "transition_fail")
                elif s["t"] >= transition_steps:
                    s["transition_ok"] = True
                    pool.place_fixture(i, s["pose"])
                    begin_b(i)
        rows = [i for i, s in enumerate(slots) if s is not None and s["stage"] == "b"]
        if rows:
            hist = np.stack([window(slots[i]["hist"], pol_b.history) for i in rows])
            a_b = pol_b.act(hist, rows)
            acts = concurrent_actions(
                pool,
                rows,
                m,
                a_b,
                (stabilizer, b_residual),
                (prev_ua, prev_ub, base),
                bounds,
                a_joints,
                b_dims,
            )
            pool.apply(rows, acts)
            pool.step(rows)
            log(rows, "concurrent", acts)
            for i in rows:
                s = slots[i]
                s["t"] += 1
                s["b_steps"] += 1
                s["progress"] = max(s["progress"], pool.fixture_progress(i))
                ok = after_step(i)
                s["hist"].append(task_b_obs(pool.cs, pool.datas[i]))
                s["hist"] = s["hist"][-pol_b.history :]
                if not ok:
                    s["dropped"] = True
                    finish(i, "dropped_during_b")
                elif pool.fixture_success(i):
                    s["b_success"] = True
                    finish(i, "")
                elif s["t"] >= b_max:
                    finish(i, "b_fail")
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
