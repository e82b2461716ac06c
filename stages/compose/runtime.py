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

  The residual policies act on the dimensions of the masks they were trained with
  (``stabilizer_mask``, ``residual_mask``; the row's by default): a stabilizer trained on the
  union of a Task-A skill's masks, or used in −Finger (mask 11111), corrects the joints the row
  preserves too and the row's other preserved joints hold ``q_hold``; a masked Task-B
  residual corrects only the dimensions the row gives Task B (−Finger: the wrist). A policy
  whose size does not fit its mask is a one-line error.

- :func:`compose_actions`, :class:`ResidualBounds`, :func:`residual_dims`,
  :func:`composite_success`: from :mod:`stages.compose.acting` (re-exported here).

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
from stages.compose.acting import (
    CONTACT_FORCE,
    ResidualBounds,
    check_dims,
    compose_actions,
    composite_success,
    concurrent_actions,
    residual_dims,
    stabilize,
    stabilizer_joints,
    transition_actions,
    window,
)
from stages.compose.protocol import ResidualPolicy
from stages.compose.scene import touch_label
from stages.compose.synthesis import Method, get_method
from stages.compose.terms import task_b_obs
from stages.compose.vec_env import CompositeVecEnv, PairWorld
from stages.primitives.reader import (
    SKILL_FIXTURES,
    BatchedFlowPolicy,
    SkillError,
    SkillItem,
    make_env,
)

# the helpers' earlier names here (the composite stage's reuse module imports them)
_check_dims, _stabilize, _window = check_dims, stabilize, window

__all__ = [
    "CONTACT_FORCE",
    "FAILURE_MODES",
    "RECORD_FIELDS",
    "ResidualBounds",
    "compose_actions",
    "composite_success",
    "residual_dims",
    "stabilizer_joints",
    "run_composite",
]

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
    "object_touched",
    "finger_mask",
)
"""Keys of a rollout record: ``task_b_progress`` is the fixture's maximum progress (0..1) reached,
``retained_fraction`` the fraction of post-held control steps the object was retained in,
``max_displacement`` its largest palm-frame displacement [m] (nan before init),
``object_touched`` what the object touched besides the hand after Task A was held
(transition and concurrent stages): ``""``, ``"fixture"``, ``"table"`` or ``"fixture+table"``
(:func:`~stages.compose.scene.touch_label`)."""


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
    touched: int = 0  # TOUCH_* flags after the hold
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
    bounds: ResidualBounds | None = None,
    exact_policy: bool = False,
    stabilizer_mask: str | None = None,
    residual_mask: str | None = None,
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
        bounds: the residuals' β (None: the defaults).
        exact_policy: base policies at batch 1 (bit-identical to their single-env path).
        stabilizer_mask: the finger mask the stabilizer was trained with (its observation and
            action are that mask's preserved joints; it corrects those the row preserves too);
            None: the row's mask.
        residual_mask: the finger mask the masked Task-B residual was trained with (it
            corrects the dimensions the row gives Task B too); None: the row's mask.

    Raises:
        SkillError: a row needs a residual policy that was not given, or no base policies.
    """
    m = get_method(method) if isinstance(method, str) else method
    bounds = bounds or ResidualBounds()
    if m.stabilizer and stabilizer is None:
        raise SkillError(f"method {m.name} needs a Task-A stabilizer (none given)")
    if m.b_residual and b_residual is None:
        raise SkillError(f"method {m.name} needs a Task-B residual (none given)")
    if world.policy_a is None or world.policy_b is None:
        raise SkillError("run_composite needs the pair's base policies (load_pair with primitives)")
    torch.set_num_threads(int(getattr(primitives_cfg, "threads", 1)))  # as held_policy does
    n = max(1, min(int(num_envs), len(indices)))
    pool = CompositeVecEnv(world, n, primitives_cfg.env.control_dt, m.finger_mask or None)
    a_joints = stabilizer_joints(pool, stabilizer_mask)
    b_dims = residual_dims(pool, m.b_residual or "masked", residual_mask)
    check_dims(m, pool, stabilizer, b_residual, len(a_joints), len(b_dims))
    b_max = int(task_b_max_steps or SKILL_FIXTURES[world.task_b][1])
    pol_a = BatchedFlowPolicy(world.policy_a, n, exact=exact_policy)
    pol_b = BatchedFlowPolicy(world.policy_b, n, exact=exact_policy)
    item = SkillItem(world.task_a, world.scene_cfg, world.object_dir, world.library.reference)
    envs_a = [make_env(primitives_cfg, item) for _ in range(n)]
    prev_ua = np.zeros((n, len(a_joints)))
    prev_ub = np.zeros((n, len(b_dims)))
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
            "object_touched": touch_label(s.touched),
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
        s.touched |= pool.cs.object_touches(pool.datas[i])
        ok = pool.retained(i)
        s.retained_steps += int(ok)
        return ok

    for i in range(n):
        start(i)
    while any(s is not None for s in slots):
        # ---- stage A: the frozen Task-A policy in its own environment --------------------
        rows = [i for i, s in enumerate(slots) if s is not None and s.stage == "a"]
        if rows:
            hist = np.stack([window(slots[i].history_a, pol_a.history) for i in rows])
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
            fractions = [(slots[i].t + 1) / transition_steps for i in rows]
            acts = transition_actions(
                pool, rows, fractions, m, stabilizer, prev_ua, base, bounds, a_joints
            )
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
            hist = np.stack([window(slots[i].history_b, pol_b.history) for i in rows])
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
