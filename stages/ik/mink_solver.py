"""Reference IK with mink: one differential-IK QP per iteration, one configuration at a time.

Tasks: a position-only :class:`mink.FrameTask` per tip (orientation cost 0; its target
orientation follows the frame so the position error is the plain world offset), or, for a tip
point offset from its site/body origin, a small point task with the same error and MuJoCo's
``mj_jac``; a :class:`mink.PostureTask` as the regulariser (its per-dof cost is the problem's
posture weight, zero on every joint that is not optimised); a :class:`mink.ConfigurationLimit`.

mink's Configuration spans the whole model. Joints that are not optimised are kept at
``problem.fixed_qpos``: those that move a tip are frozen exactly by a :class:`mink.DofFreezingTask`
equality constraint; the rest (an object's free joint) get no task gradient, so the QP leaves them
still, and their qpos is reset after every step as a guard against drift.

The mink objects (Configuration, tasks, limits) of a problem are built on its first solve and
reused, as a production per-configuration loop would do; calls on one problem are therefore not
thread-safe.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import mink
import mujoco
import numpy as np

from stages.ik.problem import IKProblem, IKProblemError, IKResult, TipTarget

__all__ = ["solve_mink"]


class _PointTask(mink.Task):
    """World position of a point fixed to a body: error ``p - x`` [m], Jacobian ``mj_jac``."""

    k = 3

    def __init__(self, body: int, local: np.ndarray, cost: float, nv: int):
        super().__init__(cost=np.full(3, cost))
        self.body, self.local, self.target = body, local, np.zeros(3)
        self._jacp = np.zeros((3, nv))

    def point(self, data: mujoco.MjData) -> np.ndarray:
        return data.xpos[self.body] + data.xmat[self.body].reshape(3, 3) @ self.local

    def compute_error(self, configuration: mink.Configuration) -> np.ndarray:
        return self.point(configuration.data) - self.target

    def compute_jacobian(self, configuration: mink.Configuration) -> np.ndarray:
        data = configuration.data
        mujoco.mj_jac(configuration.model, data, self._jacp, None, self.point(data), self.body)
        return self._jacp


def _tip_task(model: mujoco.MjModel, target: TipTarget, cost: float) -> mink.Task:
    if not np.any(target.local_offset):
        return mink.FrameTask(target.id, target.kind, position_cost=cost, orientation_cost=0.0)
    if target.kind == "site":
        body = int(model.site_bodyid[target.id])
        rot = np.empty(9)
        mujoco.mju_quat2Mat(rot, model.site_quat[target.id])
        local = model.site_pos[target.id] + rot.reshape(3, 3) @ target.local_offset
    else:
        body, local = target.id, target.local_offset
    return _PointTask(body, np.asarray(local, dtype=float), cost, model.nv)


def _tip_points(data: mujoco.MjData, problem: IKProblem, tasks: list[mink.Task]) -> np.ndarray:
    points = np.empty((problem.n_targets, 3))
    for t, (target, task) in enumerate(zip(problem.targets, tasks, strict=True)):
        if isinstance(task, _PointTask):
            points[t] = task.point(data)
        elif target.kind == "site":
            points[t] = data.site_xpos[target.id]
        else:
            points[t] = data.xpos[target.id]
    return points


def _frozen_ancestor_dofs(problem: IKProblem) -> list[int]:
    """Dofs that move some tip but are not optimised."""
    model = problem.model
    optimised = set(problem.dof_indices.tolist())
    frozen: set[int] = set()
    for target in problem.targets:
        body = int(model.site_bodyid[target.id]) if target.kind == "site" else target.id
        while body != 0:
            start, count = model.body_dofadr[body], model.body_dofnum[body]
            frozen.update(d for d in range(start, start + count) if d not in optimised)
            body = int(model.body_parentid[body])
    return sorted(frozen)


@dataclass
class _Context:
    """mink objects of one problem, built once and reused by every call (not thread-safe)."""

    configuration: mink.Configuration
    tip_tasks: list[mink.Task]
    posture: mink.PostureTask
    constraints: list[mink.Task] | None
    limits: list[mink.Limit]
    fixed_mask: np.ndarray  # (nq,) qpos entries that are not optimised


_CONTEXTS: weakref.WeakKeyDictionary[IKProblem, dict[float, _Context]] = weakref.WeakKeyDictionary()


def _context(problem: IKProblem, limit_gain: float) -> _Context:
    per_gain = _CONTEXTS.setdefault(problem, {})
    if limit_gain not in per_gain:
        per_gain[limit_gain] = _build_context(problem, limit_gain)
    return per_gain[limit_gain]


def _build_context(problem: IKProblem, limit_gain: float) -> _Context:
    model = problem.model
    tip_tasks = [
        _tip_task(model, t, float(w))
        for t, w in zip(problem.targets, problem.target_weights, strict=True)
    ]
    posture_cost = np.zeros(model.nv)
    posture_cost[problem.dof_indices] = problem.posture_weights
    posture = mink.PostureTask(model, cost=posture_cost)
    posture.set_target(problem.full_qpos(problem.posture_reference))
    frozen = _frozen_ancestor_dofs(problem)
    fixed_mask = np.ones(model.nq, dtype=bool)
    fixed_mask[problem.qpos_indices] = False
    return _Context(
        configuration=mink.Configuration(model, problem.fixed_qpos.copy()),
        tip_tasks=tip_tasks,
        posture=posture,
        constraints=[mink.DofFreezingTask(model, frozen)] if frozen else None,
        limits=[mink.ConfigurationLimit(model, gain=limit_gain)],
        fixed_mask=fixed_mask,
    )


def solve_mink(
    problem: IKProblem,
    q0: np.ndarray,
    targets_world: np.ndarray,
    *,
    max_iters: int = 200,
    tol: float = 1e-3,
    dt: float = 1.0,
    solver: str = "daqp",
    damping: float = 1e-6,
    limit_gain: float = 0.95,
    posture_reference: np.ndarray | None = None,
    converge_mask: np.ndarray | None = None,
) -> IKResult:
    """Solve one IK problem with mink, iterating differential-IK steps until every tip is close.

    Args:
        problem: Model, optimised joints, tip points, weights and regulariser.
        q0: Initial joint values, dof order [m | rad]; clipped into the limits.  # (n_dof,)
        targets_world: World target of each tip point [m].  # (n_targets, 3)
        max_iters: Most QP solves.
        tol: Converged once every tip is within this distance [m].
        dt: Integration step of mink's velocity [s]; the displacement per step does not depend on
            it, only the scale of the limit rows does.
        solver: qpsolvers backend name (``"daqp"`` recommended).
        damping: mink's global Levenberg-Marquardt damping [cost units].
        limit_gain: :class:`mink.ConfigurationLimit` gain in (0, 1].
        posture_reference: this configuration's regulariser reference, overriding the
            problem's (the PostureTask target).  # (n_dof,)
        converge_mask: targets whose errors decide convergence (default: all).  # (n_targets,)

    Returns:
        Joint values, tip errors [m], QP solves used and the convergence flag (0-d arrays).
    """
    q0, targets_world = _check_arrays(problem, q0, targets_world)
    if max_iters < 1 or tol <= 0.0 or dt <= 0.0 or not 0.0 < limit_gain <= 1.0:
        raise IKProblemError(
            "need max_iters >= 1, tol > 0, dt > 0, 0 < limit_gain <= 1; got "
            f"{max_iters}, {tol}, {dt}, {limit_gain}"
        )
    reference, mask = _overrides(problem, posture_reference, converge_mask)
    ctx = _prepared_context(problem, limit_gain, reference, problem.clip(q0), targets_world)
    configuration, tip_tasks = ctx.configuration, ctx.tip_tasks
    tasks = [*tip_tasks, ctx.posture]
    iterations, converged = 0, False
    while True:
        points = _tip_points(configuration.data, problem, tip_tasks)
        tip_error = np.linalg.norm(points - targets_world, axis=1)
        converged = bool(np.where(mask, tip_error, 0.0).max() < tol)
        if converged or iterations >= max_iters:
            break
        _aim_frame_tasks(configuration, problem, tip_tasks, targets_world)
        _qp_step(problem, ctx, tasks, dt, solver, damping)
        iterations += 1
    q = configuration.q[problem.qpos_indices].copy()
    return IKResult(
        q=q,
        tip_error=tip_error,
        iterations=np.asarray(iterations),
        converged=np.asarray(converged),
    )


def _prepared_context(
    problem: IKProblem,
    limit_gain: float,
    reference: np.ndarray,
    q0: np.ndarray,
    targets_world: np.ndarray,
) -> _Context:
    """The problem's shared context, set to this call's posture reference, start
    configuration ``q0`` (clipped) and point-task targets."""
    ctx = _context(problem, limit_gain)
    ctx.posture.set_target(problem.full_qpos(reference))  # the context is shared: set every call
    ctx.configuration.update(problem.full_qpos(q0))
    for task, target in zip(ctx.tip_tasks, targets_world, strict=True):
        if isinstance(task, _PointTask):
            task.target = target.copy()
    return ctx


def _qp_step(
    problem: IKProblem,
    ctx: _Context,
    tasks: list[mink.Task],
    dt: float,
    solver: str,
    damping: float,
) -> None:
    """One differential-IK QP solve, integrated into the context's configuration with the
    joints that are not optimised held at their fixed values."""
    configuration = ctx.configuration
    velocity = mink.solve_ik(
        configuration,
        tasks,
        dt,
        solver,
        damping=damping,
        limits=ctx.limits,
        constraints=ctx.constraints,
    )
    q_full = configuration.integrate(velocity, dt)
    q_full[ctx.fixed_mask] = problem.fixed_qpos[ctx.fixed_mask]
    configuration.update(q_full)


def _check_arrays(
    problem: IKProblem, q0: np.ndarray, targets_world: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``q0`` and ``targets_world`` as float arrays of the problem's shapes."""
    q0 = np.asarray(q0, dtype=float)
    targets_world = np.asarray(targets_world, dtype=float)
    if q0.shape != (problem.n_dof,):
        raise IKProblemError(f"q0 must have shape ({problem.n_dof},), got {q0.shape}")
    if targets_world.shape != (problem.n_targets, 3):
        raise IKProblemError(
            f"targets_world must have shape ({problem.n_targets}, 3), got {targets_world.shape}"
        )
    return q0, targets_world


def _overrides(
    problem: IKProblem, posture_reference: np.ndarray | None, converge_mask: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray]:
    """The regulariser reference and the targets that decide convergence of this call."""
    reference = problem.posture_reference
    if posture_reference is not None:
        reference = np.asarray(posture_reference, dtype=float)
        if reference.shape != (problem.n_dof,) or not np.all(np.isfinite(reference)):
            raise IKProblemError(
                f"posture_reference must be {problem.n_dof} finite numbers, got {reference.shape}"
            )
    mask = np.ones(problem.n_targets, dtype=bool)
    if converge_mask is not None:
        mask = np.asarray(converge_mask, dtype=bool)
        if mask.shape != (problem.n_targets,):
            raise IKProblemError(
                f"converge_mask must have shape ({problem.n_targets},), got {mask.shape}"
            )
    return reference, mask


def _aim_frame_tasks(
    configuration: mink.Configuration,
    problem: IKProblem,
    tip_tasks: list[mink.Task],
    targets_world: np.ndarray,
) -> None:
    """Points each frame task at its target, keeping the frame's current orientation (so the
    task's error is the plain position offset)."""
    for target, task, goal in zip(problem.targets, tip_tasks, targets_world, strict=True):
        if isinstance(task, mink.FrameTask):
            frame = configuration.get_transform_frame_to_world(target.id, target.kind)
            task.set_target(mink.SE3(np.concatenate([frame.wxyz_xyz[:4], goal])))
