"""Runtime composition of two frozen skills (issue 28), batched over rollouts.

API (what the composite evaluation calls):

- :func:`run_composite` ``(world, method, indices, seed, primitives_cfg, ...)`` -> one record
  (:data:`RECORD_FIELDS`) per rollout index. A rollout runs in three stages:

  1. **Task A**: the frozen Task-A policy from its own episode start
     (:class:`~stages.primitives.task_a_env.TaskAEnv` in the fixture-less skill scene, the
     primitives artifact's settings, exactly the environment it was evaluated in) until it is
     held (success for ``hold_steps``) or times out (``init_fail``). The held state is copied
     into the composite scene by name (:meth:`CompositeScene.copy_from_skill`, exact) and
     ``q_hold`` is the last commanded action clipped into range (held_policy's reference).
  2. **Transition** (``transition_steps``; skipped by −Trans.): the wrist moves (smoothstep)
     from the held pose to Task B's start wrist (:data:`START_WRIST`), the released fingers
     open toward the open pose (masked rows; unmasked rows keep every finger at ``q_hold``),
     the preserved ones hold ``q_hold`` (+ the stabilizer where the row has one). The fixture
     stays parked during the motion and is placed (a pose drawn from Task B's pose range) at
     its end: the door's and microwave's ranges overlap the held hand and object at the
     Task-A pose (measured: see benchmarks/compose_env.py and the report), while at Task B's
     start wrist no fixture pose touches hand or object. A drop here is ``transition_fail``.
     −Trans. places the fixture as soon as Task A is held and Task B starts from there.
  3. **Concurrent**: the frozen Task-B policy reads its own observation layout
     (:func:`~stages.compose.terms.task_b_obs`), history starting with its first
     observation repeated; the action is synthesized per the row's switches
     (:func:`compose_actions`). The rollout ends at Task B's success, at a drop
     (``dropped_during_b``) or after Task B's ``max_steps`` (``b_fail``).

  Composite success = ``retained_throughout and task_b_success`` (S_A·S_B).

  The residual policies must act on the row's dimensions: the stabilizer on the preserved
  joints of the row's mask, the Task-B residual on the row's residual dimensions (a one-line
  error otherwise); −Finger (mask 11111) therefore needs a stabilizer and a wrist-only
  residual trained with ``finger_mask="11111"``.

- :func:`compose_actions` the concurrent stage's action synthesis (shared with the Task-B
  residual environments).

Seeds: rollout ``g`` draws everything (Task-A start, policy sampler seeds, fixture pose, in that
order) from ``item_rng(seed, g)``, so a record depends on neither ``num_envs`` nor the worker
count (the base policies run in fixed blocks: :class:`~stages.primitives.policy.
BatchedFlowPolicy`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from pipeline.registry import item_rng
from stages.compose.protocol import ResidualPolicy
from stages.compose.synthesis import (
    Method,
    blend,
    get_method,
    residual_command,
    stabilizer_command,
    synthesize,
)
from stages.compose.terms import phase, stabilizer_obs, task_b_obs, task_b_residual_obs
from stages.compose.vec_env import CompositeVecEnv, PairWorld
from stages.primitives.policy import BatchedFlowPolicy
from stages.primitives.reader import SkillItem, make_env
from stages.primitives.skill import SkillError
from stages.primitives.task_b import SKILL_FIXTURES

__all__ = [
    "CONTACT_FORCE",
    "FAILURE_MODES",
    "RECORD_FIELDS",
    "ResidualBounds",
    "compose_actions",
    "composite_success",
    "residual_dims",
    "run_composite",
]

CONTACT_FORCE = 0.05
"""A finger touches the object above this normal force [N] (the held states' threshold)."""
FAILURE_MODES = ("init_fail", "transition_fail", "dropped_during_b", "b_fail", "")
RECORD_FIELDS = (
    "pair",
    "method",
    "seed",
    "rollout",
    "init_ok",
    "transition_ok",
    "retained_throughout",
    "task_b_success",
    "success",
    "failure_mode",
    "steps",
    "task_a_steps",
    "transition_steps",
    "task_b_steps",
    "task_b_progress",
    "retained_fraction",
    "max_displacement",
    "finger_mask",
)
"""Keys of a rollout record: ``task_b_progress`` is the fixture's maximum progress (0..1) reached,
``retained_fraction`` the fraction of post-held control steps the object was retained in,
``max_displacement`` its largest palm-frame displacement [m] (nan before init)."""


@dataclass(frozen=True)
class ResidualBounds:
    """The residuals' per-dimension bounds.

    Attributes:
        stabilizer: β of the preserved joints [rad] (one number for every joint).
        wrist_translation: β of the Task-B residual on the wrist slides [m].
        wrist_rotation: β on the wrist rotations [rad].
        fingers: β on the finger joints [rad].
    """

    stabilizer: float = 0.15
    wrist_translation: float = 0.02
    wrist_rotation: float = 0.1
    fingers: float = 0.2

    def task_b(self, dims: np.ndarray, n_action: int) -> np.ndarray:
        """β over the whole action, 0 outside ``dims`` (the residual's dimensions)."""
        full = np.full(n_action, self.fingers)
        full[:3], full[3:6] = self.wrist_translation, self.wrist_rotation
        out = np.zeros(n_action)
        out[dims] = full[dims]
        return out


def composite_success(retained_throughout: bool, task_b_success: bool) -> bool:
    """S_A · S_B: Task B done with Task A's outcome kept throughout (neither alone counts)."""
    return bool(retained_throughout) and bool(task_b_success)


def residual_dims(pool: CompositeVecEnv, kind: str) -> np.ndarray:
    """The action dimensions a Task-B residual of ``kind`` ("masked"/"full") writes."""
    return np.flatnonzero(pool.m_b) if kind == "masked" else np.arange(len(pool.m_b))


def compose_actions(
    pool: CompositeVecEnv,
    rows: Sequence[int],
    method: Method,
    a_b: np.ndarray,
    u_b: np.ndarray | None,
    u_a: np.ndarray | None,
    bounds: ResidualBounds,
) -> tuple[np.ndarray, np.ndarray]:
    """The concurrent stage's actions and the base actions the stabilizer observes.

    Args:
        pool: the environments.
        rows: environment indices.
        method: the row's switches.
        a_b: the frozen Task-B actions.  # (R, n_action)
        u_b: the Task-B residuals on :func:`residual_dims` (None: no residual).  # (R, D)
        u_a: the stabilizer's residuals on the preserved joints (None: q_hold).  # (R, P)
        bounds: the β's.

    Returns:
        (actions, base): the synthesized actions and, per row, the Task-B side with the
        preserved joints at q_hold (the stabilizer's "executed base action").
    """
    n_action = len(pool.m_a)
    b = np.asarray(a_b, dtype=np.float64).copy()
    if u_b is not None:
        dims = residual_dims(pool, method.b_residual)
        beta = bounds.task_b(dims, n_action)
        full_u = np.zeros_like(b)
        full_u[:, dims] = u_b
        b = residual_command(b, full_u, beta)
    pres = 6 + pool.preserved
    out, base = np.empty_like(b), np.empty_like(b)
    for k, i in enumerate(rows):
        a_a = pool.q_hold[i].copy()
        if u_a is not None:
            beta_a = np.full(len(pres), bounds.stabilizer)
            a_a[pres] = stabilizer_command(
                pool.q_hold[i, pres], u_a[k], beta_a, pool.lo[pres], pool.hi[pres]
            )
        base[k] = synthesize(pool.q_hold[i], b[k], pool.m_a, pool.m_b)
        if method.masked == "mask":
            a_a[:6] = 0.0  # Task A commands no wrist motion (the mask gives the wrist to B)
            out[k] = synthesize(a_a, b[k], pool.m_a, pool.m_b)
        elif method.masked == "blend":
            out[k] = blend(a_a, b[k])
        else:
            out[k] = b[k]
    return out, base


@dataclass
class _Slot:
    """One environment's rollout in progress."""

    g: int  # global rollout index
    stage: str  # "a", "transition", "b", "done"
    env_a: object
    history_a: list
    t: int = 0  # steps in the stage
    a_steps: int = 0
    tr_steps: int = 0
    b_steps: int = 0
    held_steps: int = 0
    retained_steps: int = 0
    max_disp: float = float("nan")
    progress: float = 0.0
    init_ok: bool = False
    transition_ok: bool = False
    b_success: bool = False
    dropped: bool = False
    fixture_pose: np.ndarray | None = None
    seed_b: int = 0
    history_b: list | None = None
    last_a: np.ndarray | None = None


def run_composite(
    world: PairWorld,
    method: str | Method,
    indices: Sequence[int],
    seed: int,
    primitives_cfg,
    *,
    stabilizer: ResidualPolicy | None = None,
    b_residual: ResidualPolicy | None = None,
    num_envs: int = 16,
    transition_steps: int = 25,
    task_b_max_steps: int | None = None,
    bounds: ResidualBounds = ResidualBounds(),
    exact_policy: bool = False,
) -> list[dict]:
    """Composite rollouts of one pair under one row's switches (module docstring).

    Args:
        world: the pair (:func:`~stages.compose.vec_env.load_pair` with base policies).
        method: a row name of :data:`~stages.compose.synthesis.METHODS` or its switches.
        indices: global rollout indices (their seeds: ``item_rng(seed, index)``).
        seed: base seed.
        primitives_cfg: the primitives artifact's config (Task A's environment settings).
        stabilizer: the Task-A stabilizer (rows with ``stabilizer``); its observation is
            :func:`~stages.compose.terms.stabilizer_obs` of the pair's preserved joints.
        b_residual: the Task-B residual (rows with ``b_residual``).
        num_envs: environments stepped together (does not change the records).
        transition_steps: control steps of the transition.
        task_b_max_steps: Task B's time limit (None: the skill's default).
        bounds: the residuals' β.
        exact_policy: base policies at batch 1 (bit-identical to their single-env path).

    Raises:
        SkillError: a row needs a residual policy that was not given, or no base policies.
    """
    m = get_method(method) if isinstance(method, str) else method
    if m.stabilizer and stabilizer is None:
        raise SkillError(f"method {m.name} needs a Task-A stabilizer (none given)")
    if m.b_residual and b_residual is None:
        raise SkillError(f"method {m.name} needs a Task-B residual (none given)")
    if world.policy_a is None or world.policy_b is None:
        raise SkillError("run_composite needs the pair's base policies (load_pair with primitives)")
    torch.set_num_threads(int(getattr(primitives_cfg, "threads", 1)))  # as held_policy does
    n = max(1, min(int(num_envs), len(indices)))
    pool = CompositeVecEnv(world, n, primitives_cfg.env.control_dt, m.finger_mask or None)
    _check_dims(m, pool, stabilizer, b_residual)
    b_max = int(task_b_max_steps or SKILL_FIXTURES[world.task_b][1])
    pol_a = BatchedFlowPolicy(world.policy_a, n, exact=exact_policy)
    pol_b = BatchedFlowPolicy(world.policy_b, n, exact=exact_policy)
    item = SkillItem(world.task_a, world.scene_cfg, world.object_dir, world.library.reference)
    envs_a = [make_env(primitives_cfg, item) for _ in range(n)]
    prev_ua = np.zeros((n, len(pool.preserved)))
    prev_ub = np.zeros((n, len(residual_dims(pool, m.b_residual or "masked"))))
    base = np.zeros((n, len(pool.m_a)))
    queue = list(indices)[::-1]
    slots: list[_Slot | None] = [None] * n
    records: dict[int, dict] = {}

    def start(i: int) -> None:
        g = queue.pop()
        rng = item_rng(seed, g)
        s_env, s_a, s_b, s_pose = (int(x) for x in rng.integers(0, 2**62, 4))
        env = envs_a[i]
        obs = env.reset(np.random.default_rng(s_env))
        pol_a.reset(i, s_a)
        pose = world.scene.fixture.poses.sample(np.random.default_rng(s_pose))
        slots[i] = _Slot(g, "a", env, [obs], fixture_pose=pose, seed_b=s_b)
        prev_ua[i] = 0.0
        prev_ub[i] = 0.0

    def finish(i: int, mode: str) -> None:
        s = slots[i]
        retained = s.init_ok and not s.dropped and s.transition_ok
        records[s.g] = {
            "pair": f"{world.task_a}__{world.task_b}",
            "method": m.name,
            "seed": int(seed),
            "rollout": int(s.g),
            "init_ok": s.init_ok,
            "transition_ok": s.transition_ok,
            "retained_throughout": retained,
            "task_b_success": s.b_success,
            "success": composite_success(retained, s.b_success),
            "failure_mode": mode,
            "steps": s.a_steps + s.tr_steps + s.b_steps,
            "task_a_steps": s.a_steps,
            "transition_steps": s.tr_steps,
            "task_b_steps": s.b_steps,
            "task_b_progress": s.progress,
            "retained_fraction": s.retained_steps / s.held_steps if s.held_steps else 0.0,
            "max_displacement": s.max_disp,
            "finger_mask": pool.finger_mask if m.masked != "none" else "",
        }
        slots[i] = None
        if queue:
            start(i)

    def begin_b(i: int) -> None:
        s = slots[i]
        s.stage, s.t = "b", 0
        pol_b.reset(i, s.seed_b)
        s.history_b = [task_b_obs(pool.cs, pool.datas[i])]

    def after_step(i: int) -> bool:
        """Book-keeping after a post-held step; False when the object was dropped."""
        s = slots[i]
        disp = pool.offsets(i)[0] if np.isfinite(pool.datas[i].qpos).all() else np.inf
        s.held_steps += 1
        s.max_disp = disp if not np.isfinite(s.max_disp) else max(s.max_disp, disp)
        ok = pool.retained(i)
        s.retained_steps += int(ok)
        return ok

    for i in range(n):
        start(i)
    while any(s is not None for s in slots):
        # ---- stage A: the frozen Task-A policy in its own environment --------------------
        rows = [i for i, s in enumerate(slots) if s is not None and s.stage == "a"]
        if rows:
            hist = np.stack([_window(slots[i].history_a, pol_a.history) for i in rows])
            acts = pol_a.act(hist, rows)
            for k, i in enumerate(rows):
                s = slots[i]
                s.history_a.append(s.env_a.step(acts[k]))
                s.history_a = s.history_a[-pol_a.history :]
                s.a_steps += 1
                s.last_a = acts[k]
                if s.env_a.held:
                    s.init_ok = True
                    pool.cs.copy_from_skill(s.env_a.data, pool.models[i], pool.datas[i])
                    pool.mark_held(i, np.clip(acts[k], pool.lo, pool.hi))
                    base[i] = pool.q_hold[i]  # what the stabilizer sees before any base action
                    if m.transition:
                        pool.begin_transition(i)
                        s.stage, s.t = "transition", 0
                    else:
                        s.transition_ok = True
                        pool.place_fixture(i, s.fixture_pose)
                        begin_b(i)
                elif s.env_a.done:
                    finish(i, "init_fail")
        # ---- transition -------------------------------------------------------------------
        rows = [i for i, s in enumerate(slots) if s is not None and s.stage == "transition"]
        if rows:
            u_a = _stabilize(stabilizer if m.stabilizer else None, pool, rows, prev_ua, base, True)
            acts = np.stack(
                [
                    pool.transition_action(
                        i, (slots[i].t + 1) / transition_steps, m.masked != "none"
                    )
                    for i in rows
                ]
            )
            base[rows] = acts
            if u_a is not None:
                pres = 6 + pool.preserved
                for k, i in enumerate(rows):
                    beta = np.full(len(pres), bounds.stabilizer)
                    acts[k, pres] = stabilizer_command(
                        pool.q_hold[i, pres], u_a[k], beta, pool.lo[pres], pool.hi[pres]
                    )
                prev_ua[rows] = np.clip(np.nan_to_num(u_a), -1, 1)
            pool.apply(rows, acts)
            pool.step(rows)
            for i in rows:
                s = slots[i]
                s.t += 1
                s.tr_steps += 1
                if not after_step(i):
                    s.dropped = True
                    finish(i, "transition_fail")
                elif s.t >= transition_steps:
                    s.transition_ok = True
                    pool.place_fixture(i, s.fixture_pose)
                    begin_b(i)
        # ---- concurrent -------------------------------------------------------------------
        rows = [i for i, s in enumerate(slots) if s is not None and s.stage == "b"]
        if rows:
            hist = np.stack([_window(slots[i].history_b, pol_b.history) for i in rows])
            a_b = pol_b.act(hist, rows)
            u_a = _stabilize(stabilizer if m.stabilizer else None, pool, rows, prev_ua, base, False)
            u_b = None
            if m.b_residual:
                obs = np.stack(
                    [
                        task_b_residual_obs(
                            pool.cs,
                            pool.datas[i],
                            pool.held_pos[i],
                            prev_ub[i],
                            a_b[k],
                            CONTACT_FORCE,
                        )
                        for k, i in enumerate(rows)
                    ]
                )
                u_b = np.clip(np.nan_to_num(b_residual.act(obs.astype(np.float32))), -1, 1)
                prev_ub[rows] = u_b
            acts, base_rows = compose_actions(pool, rows, m, a_b, u_b, u_a, bounds)
            base[rows] = base_rows
            if u_a is not None:
                prev_ua[rows] = np.clip(np.nan_to_num(u_a), -1, 1)
            pool.apply(rows, acts)
            pool.step(rows)
            for i in rows:
                s = slots[i]
                s.t += 1
                s.b_steps += 1
                s.progress = max(s.progress, pool.fixture_progress(i))
                ok = after_step(i)
                s.history_b.append(task_b_obs(pool.cs, pool.datas[i]))
                s.history_b = s.history_b[-pol_b.history :]
                if not ok:
                    s.dropped = True
                    finish(i, "dropped_during_b")
                elif pool.fixture_success(i):
                    s.b_success = True
                    finish(i, "")
                elif s.t >= b_max:
                    finish(i, "b_fail")
    return [records[g] for g in indices]


def _check_dims(m: Method, pool: CompositeVecEnv, stabilizer, b_residual) -> None:
    """The residual policies must act on the row's dimensions (−Finger's, mask 11111, are
    not the pair's: that row needs policies trained with ``finger_mask="11111"``)."""
    if m.stabilizer and stabilizer.act_dim != len(pool.preserved):
        raise SkillError(
            f"method {m.name}: the stabilizer acts on {stabilizer.act_dim} joints, mask "
            f"{pool.finger_mask} preserves {len(pool.preserved)} (train it with that mask)"
        )
    if m.b_residual:
        want = len(residual_dims(pool, m.b_residual))
        if b_residual.act_dim != want:
            raise SkillError(
                f"method {m.name}: the Task-B residual acts on {b_residual.act_dim} dimensions,"
                f" the row's residual owns {want} (mask {pool.finger_mask}, {m.b_residual})"
            )


def _window(history: list, size: int) -> np.ndarray:
    """The last ``size`` observations, the first repeated until there are enough."""
    window = history[-size:]
    if len(window) < size:
        window = [window[0]] * (size - len(window)) + window
    return np.asarray(window)


def _stabilize(policy, pool, rows, prev_u, base, in_transition: bool):
    """The stabilizer's residuals for ``rows`` (None without a stabilizer)."""
    if policy is None:
        return None
    obs = np.stack(
        [
            stabilizer_obs(
                pool.cs,
                pool.datas[i],
                pool.preserved,
                prev_u[i],
                base[i],
                phase(in_transition, _since_held(pool, i)),
                CONTACT_FORCE,
            )
            for i in rows
        ]
    )
    return np.asarray(policy.act(obs.astype(np.float32)), dtype=np.float64)


def _since_held(pool: CompositeVecEnv, i: int) -> float:
    return float(pool.datas[i].time - pool.held_time[i])
