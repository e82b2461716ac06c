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
  :func:`composite_success`: from :mod:`stages.compose.acting` (re-exported here);
  :data:`RECORD_FIELDS`, :data:`FAILURE_MODES`: from :mod:`stages.compose.slots`, the slot
  loop that steps a rollout through the stages and builds its record (shared with the
  composite stage's Task-A-phase reuse, :mod:`stages.composite.reuse`).

Seeds: rollout ``g`` draws everything (Task-A start, policy sampler seeds, fixture pose, in that
order) from ``item_rng(seed, g)``, so a record depends on neither ``num_envs`` nor the worker
count (the base policies run in fixed blocks: :class:`~stages.primitives.policy.
BatchedFlowPolicy`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from stages.compose.acting import (
    CONTACT_FORCE,
    ResidualBounds,
    compose_actions,
    composite_success,
    residual_dims,
    stabilizer_joints,
)
from stages.compose.protocol import ResidualPolicy
from stages.compose.slots import (
    FAILURE_MODES,
    RECORD_FIELDS,
    HeldSlots,
    Slot,
    rollout_seeds,
    row_method,
    step_task_a,
)
from stages.compose.synthesis import Method
from stages.compose.vec_env import PairWorld
from stages.primitives.reader import BatchedFlowPolicy, SkillError, SkillItem, make_env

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
    task_b_view: str = "measured",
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
        task_b_view: what the frozen Task-B policy reads of the preserved fingers in a masked
            row (:class:`~stages.compose.terms.TaskBView`): as trained,
            ``compose.env.task_b_view``.

    Raises:
        SkillError: a row needs a residual policy that was not given, or no base policies.
    """
    m = row_method(method, stabilizer, b_residual)
    if world.policy_a is None or world.policy_b is None:
        raise SkillError("run_composite needs the pair's base policies (load_pair with primitives)")
    torch.set_num_threads(int(getattr(primitives_cfg, "threads", 1)))  # as held_policy does
    n = max(1, min(int(num_envs), len(indices)))
    run = HeldSlots(
        world,
        m,
        n,
        seed,
        primitives_cfg.env.control_dt,
        stabilizer=stabilizer,
        b_residual=b_residual,
        transition_steps=transition_steps,
        task_b_max_steps=task_b_max_steps,
        bounds=bounds,
        exact_policy=exact_policy,
        stabilizer_mask=stabilizer_mask,
        residual_mask=residual_mask,
        task_b_view=task_b_view,
    )
    pol_a = BatchedFlowPolicy(world.policy_a, n, exact=exact_policy)
    item = SkillItem(world.task_a, world.scene_cfg, world.object_dir, world.library.reference)
    envs_a = [make_env(primitives_cfg, item) for _ in range(n)]
    queue = list(indices)[::-1]
    slots = run.slots

    def start(i: int) -> None:
        """The next rollout into slot ``i``, at its Task-A episode start."""
        if not queue:
            return
        g = queue.pop()
        s_env, s_a, s_b, s_pose = rollout_seeds(seed, g)
        obs = envs_a[i].reset(np.random.default_rng(s_env))
        pol_a.reset(i, s_a)
        slots[i] = Slot(g, "a", envs_a[i], [obs], seed_b=s_b, seed_pose=s_pose)

    def task_a() -> None:
        """The frozen Task-A policy in its own environment until held or timed out."""
        rows = run.rows("a")
        if rows:
            for i, act in step_task_a(pol_a, slots, rows):
                env = slots[i].env_a
                if env.held:
                    run.hold(i, env.data, act)
                elif env.done:
                    run.finish(i, "init_fail")

    records = run.run(start, task_a)
    return [records[g] for g in indices]
