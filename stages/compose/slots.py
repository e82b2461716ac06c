"""The slot loop of the runtime composition (issue 28): one place that steps a rollout through
its stages in a pool of composite environments and builds its record.

API (what :func:`stages.compose.runtime.run_composite` and the composite stage's Task-A-phase
reuse, :mod:`stages.composite.reuse`, call):

- :class:`Slot`: one environment's rollout in progress (its counters and seeds).
- :func:`rollout_seeds` ``(seed, g)``: rollout ``g``'s seeds (Task-A start, Task-A and Task-B
  policy samplers, fixture pose), drawn in that order from ``item_rng(seed, g)``.
- :func:`step_task_a`: one batched step of the frozen Task-A policy, each slot in its own
  skill environment; yields after each row's step so the caller decides what a held or timed
  out Task A leads to (the runtime: the later stages; the reuse: a stored Task-A phase).
- :class:`HeldSlots`: the stages after Task A is held, over a :class:`~stages.compose.vec_env.
  CompositeVecEnv`: :meth:`HeldSlots.hold` copies a held skill state into a slot's composite
  environment, :meth:`HeldSlots.run` steps the transition and concurrent stages of every slot
  (with a caller's Task-A step first, where slots start in Task A) and refills a finished
  slot with the caller's ``fill`` hook, :meth:`HeldSlots.record` builds a record
  (:data:`RECORD_FIELDS`).
- :func:`row_method`: a row's switches, refused when it needs a residual that was not given.

The stages and the seeds are described in :mod:`stages.compose.runtime`'s docstring.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from pipeline.registry import item_rng
from stages.compose.acting import (
    ResidualBounds,
    check_dims,
    composite_success,
    concurrent_actions,
    residual_dims,
    stabilizer_joints,
    transition_actions,
    window,
)
from stages.compose.scene import touch_label
from stages.compose.synthesis import Method, get_method
from stages.compose.terms import TaskBView
from stages.compose.vec_env import CompositeVecEnv, PairWorld
from stages.primitives.reader import SKILL_FIXTURES, BatchedFlowPolicy, SkillError

__all__ = [
    "FAILURE_MODES",
    "RECORD_FIELDS",
    "HeldSlots",
    "Slot",
    "rollout_seeds",
    "row_method",
    "step_task_a",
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
class Slot:
    """One environment's rollout in progress."""

    g: int  # global rollout index
    stage: str  # "a", "transition", "b" ("" before the hold where Task A ran elsewhere)
    env_a: object = None  # the Task-A skill environment (stage "a")
    history_a: list | None = None
    seed_b: int = 0  # the Task-B policy's sampler seed
    seed_pose: int = 0  # the seed of the fixture pose (drawn from Task B's pose range)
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
    history_b: list | None = None


def rollout_seeds(seed: int, g: int) -> tuple[int, int, int, int]:
    """Rollout ``g``'s seeds: (Task-A start, Task-A sampler, Task-B sampler, fixture pose)."""
    s_env, s_a, s_b, s_pose = (int(x) for x in item_rng(seed, g).integers(0, 2**62, 4))
    return s_env, s_a, s_b, s_pose


def row_method(method: str | Method, stabilizer, b_residual) -> Method:
    """The row's switches (a name of :data:`~stages.compose.synthesis.METHODS` or them).

    Raises:
        SkillError: the row needs a residual policy that was not given.
    """
    m = get_method(method) if isinstance(method, str) else method
    if m.stabilizer and stabilizer is None:
        raise SkillError(f"method {m.name} needs a Task-A stabilizer (none given)")
    if m.b_residual and b_residual is None:
        raise SkillError(f"method {m.name} needs a Task-B residual (none given)")
    return m


def step_task_a(
    pol: BatchedFlowPolicy, slots: Sequence[Slot | None], rows: Sequence[int]
) -> Iterator[tuple[int, np.ndarray]]:
    """One control step of the frozen Task-A policy for ``rows`` (slots in stage "a"), one
    network call for all: yields ``(row, action)`` after that row's skill environment
    stepped (the caller may finish or refill the slot before the next row steps)."""
    hist = np.stack([window(slots[i].history_a, pol.history) for i in rows])
    acts = pol.act(hist, rows)
    for k, i in enumerate(rows):
        s = slots[i]
        s.history_a.append(s.env_a.step(acts[k]))
        s.history_a = s.history_a[-pol.history :]
        s.a_steps += 1
        yield i, acts[k]


class HeldSlots:
    """``n`` slots of one pair and one row after Task A is held (module docstring).

    Args:
        world: the pair (with its base policies).
        m: the row's switches (:func:`row_method`).
        n: environments stepped together.
        seed: the base seed (the records' ``seed``).
        control_dt: the control period [s] (the primitives config's).
        stabilizer, b_residual: the row's residual policies (None: none).
        transition_steps: control steps of the transition.
        task_b_max_steps: Task B's time limit (None: the skill's default).
        bounds: the residuals' β.
        exact_policy: the Task-B base policy at batch 1.
        stabilizer_mask, residual_mask: the masks the residuals were trained with (None: the
            row's).
        on_step: called ``(rows, phase, actions)`` after every transition ("transition") and
            concurrent ("concurrent") step with the actions written (None: nothing).
        task_b_view: what the frozen Task-B policy reads of the preserved fingers in a masked
            row (:class:`~stages.compose.terms.TaskBView`; ``compose.env.task_b_view``).

    Raises:
        SkillError: a residual's size does not fit its mask.
    """

    def __init__(
        self,
        world: PairWorld,
        m: Method,
        n: int,
        seed: int,
        control_dt: float,
        *,
        stabilizer=None,
        b_residual=None,
        transition_steps: int = 25,
        task_b_max_steps: int | None = None,
        bounds: ResidualBounds | None = None,
        exact_policy: bool = False,
        stabilizer_mask: str | None = None,
        residual_mask: str | None = None,
        on_step: Callable[[Sequence[int], str, np.ndarray], None] | None = None,
        task_b_view: str = "measured",
    ) -> None:
        self.world, self.m, self.n, self.seed = world, m, n, int(seed)
        self.stabilizer, self.b_residual = stabilizer, b_residual
        self.bounds = bounds or ResidualBounds()
        self.transition_steps = int(transition_steps)
        self.pool = pool = CompositeVecEnv(world, n, control_dt, m.finger_mask or None)
        self.a_joints = stabilizer_joints(pool, stabilizer_mask)
        self.b_dims = residual_dims(pool, m.b_residual or "masked", residual_mask)
        check_dims(m, pool, stabilizer, b_residual, len(self.a_joints), len(self.b_dims))
        self.b_max = int(task_b_max_steps or SKILL_FIXTURES[world.task_b][1])
        self.pol_b = BatchedFlowPolicy(world.policy_b, n, exact=exact_policy)
        hidden = pool.preserved if m.masked == "mask" else ()
        self.view = TaskBView(pool.open_q, hidden, pool.lo, pool.hi, n, task_b_view)
        self.prev_ua = np.zeros((n, len(self.a_joints)))
        self.prev_ub = np.zeros((n, len(self.b_dims)))
        self.base = np.zeros((n, len(pool.m_a)))
        self.on_step = on_step
        self.slots: list[Slot | None] = [None] * n
        self.records: dict[int, dict] = {}
        self._fill: Callable[[int], None] = lambda i: None

    # ---- a rollout's record -----------------------------------------------------------------

    def record(self, s: Slot, mode: str) -> dict:
        """The record of slot ``s`` ending in failure mode ``mode`` (:data:`RECORD_FIELDS`)."""
        retained = s.init_ok and not s.dropped and s.transition_ok
        return {
            "pair": f"{self.world.task_a}__{self.world.task_b}",
            "method": self.m.name,
            "seed": self.seed,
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
            "finger_mask": self.pool.finger_mask if self.m.masked != "none" else "",
        }

    def finish(self, i: int, mode: str) -> None:
        """Slot ``i``'s rollout ends in ``mode``: its record, then the ``fill`` hook."""
        s = self.slots[i]
        self.records[s.g] = self.record(s, mode)
        self.slots[i] = None
        self._fill(i)

    # ---- the stages after the hold ------------------------------------------------------------

    def hold(self, i: int, skill_data, action: np.ndarray) -> None:
        """Slot ``i``'s Task A is held in ``skill_data`` (the skill scene's state) with last
        commanded action ``action``: the state copied into environment ``i`` by name (exact),
        ``q_hold`` the action clipped into range, then the transition (or, −Trans., the
        fixture placed and Task B)."""
        s, pool = self.slots[i], self.pool
        s.init_ok = True
        pool.cs.copy_from_skill(skill_data, pool.models[i], pool.datas[i])
        pool.mark_held(i, np.clip(action, pool.lo, pool.hi))
        self.base[i] = pool.q_hold[i]  # what the stabilizer sees before any base action
        self.prev_ua[i] = 0.0
        self.prev_ub[i] = 0.0
        if self.m.transition:
            pool.begin_transition(i)
            s.stage, s.t = "transition", 0
        else:
            self._begin_b(i)

    def _begin_b(self, i: int) -> None:
        s = self.slots[i]
        s.transition_ok = True
        pose = self.world.scene.fixture.poses.sample(np.random.default_rng(s.seed_pose))
        self.pool.place_fixture(i, pose)
        s.stage, s.t = "b", 0
        self.pol_b.reset(i, s.seed_b)
        self.view.start(i)
        s.history_b = [self.view.obs(self.pool.cs, self.pool.datas[i], i)]

    def _after_step(self, i: int) -> bool:
        """Book-keeping after a post-held step; False when the object was dropped."""
        s, pool = self.slots[i], self.pool
        disp = pool.displacement(i) if np.isfinite(pool.datas[i].qpos).all() else np.inf
        s.held_steps += 1
        s.max_disp = disp if not np.isfinite(s.max_disp) else max(s.max_disp, disp)
        s.touched |= pool.cs.object_touches(pool.datas[i])
        ok = pool.retained(i)
        s.retained_steps += int(ok)
        return ok

    def rows(self, stage: str) -> list[int]:
        """The slots in ``stage``."""
        return [i for i, s in enumerate(self.slots) if s is not None and s.stage == stage]

    def run(
        self, fill: Callable[[int], None], task_a: Callable[[], None] | None = None
    ) -> dict[int, dict]:
        """Fill every slot (``fill(i)``: the next rollout into slot ``i``, or leave it None),
        then step until every slot is empty: per iteration ``task_a()`` (the Task-A stage's
        step, where slots start in it), a transition step and a concurrent step. A finished
        slot is refilled by ``fill``. Returns the records by rollout index."""
        self._fill = fill
        for i in range(self.n):
            fill(i)
        while any(s is not None for s in self.slots):
            if task_a is not None:
                task_a()
            self._step_transition()
            self._step_concurrent()
        return self.records

    def _step_transition(self) -> None:
        rows, pool = self.rows("transition"), self.pool
        if not rows:
            return
        fractions = [(self.slots[i].t + 1) / self.transition_steps for i in rows]
        acts = transition_actions(
            pool,
            rows,
            fractions,
            self.m,
            self.stabilizer,
            self.prev_ua,
            self.base,
            self.bounds,
            self.a_joints,
        )
        pool.apply(rows, acts)
        pool.step(rows)
        if self.on_step is not None:
            self.on_step(rows, "transition", acts)
        for i in rows:
            s = self.slots[i]
            s.t += 1
            s.tr_steps += 1
            if not self._after_step(i):
                s.dropped = True
                self.finish(i, "transition_fail")
            elif s.t >= self.transition_steps:
                self._begin_b(i)

    def _step_concurrent(self) -> None:
        rows, pool = self.rows("b"), self.pool
        if not rows:
            return
        hist = np.stack([window(self.slots[i].history_b, self.pol_b.history) for i in rows])
        a_b = self.pol_b.act(hist, rows)
        for j, i in enumerate(rows):
            self.view.commanded(i, a_b[j])
        acts = concurrent_actions(
            pool,
            rows,
            self.m,
            a_b,
            (self.stabilizer, self.b_residual),
            (self.prev_ua, self.prev_ub, self.base),
            self.bounds,
            self.a_joints,
            self.b_dims,
        )
        pool.apply(rows, acts)
        pool.step(rows)
        if self.on_step is not None:
            self.on_step(rows, "concurrent", acts)
        for i in rows:
            s = self.slots[i]
            s.t += 1
            s.b_steps += 1
            s.progress = max(s.progress, pool.fixture_progress(i))
            ok = self._after_step(i)
            s.history_b.append(self.view.obs(pool.cs, pool.datas[i], i))
            s.history_b = s.history_b[-self.pol_b.history :]
            if not ok:
                s.dropped = True
                self.finish(i, "dropped_during_b")
            elif pool.fixture_success(i):
                s.b_success = True
                self.finish(i, "")
            elif s.t >= self.b_max:
                self.finish(i, "b_fail")
