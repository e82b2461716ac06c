"""Batched Levenberg-Marquardt IK over many configurations at once (NumPy, CPU).

Each iteration runs one vectorised forward-kinematics pass (:mod:`stages.ik.kinematics`) for
every still-active configuration, builds the Gauss-Newton system of the objective in
:mod:`stages.ik.problem` and solves it with per-configuration adaptive damping. Box joint limits
are kept by active-set clamping: dofs at a bound whose step points outwards are frozen, the
system is solved again without them, and the step is clipped into the box. Configurations leave
the batch once every tip is within ``tol`` (converged), or when their steps stall or the damping
explodes (not converged).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from stages.ik.kinematics import forward_kinematics, jacobians_from
from stages.ik.problem import IKProblem, IKProblemError, IKResult

__all__ = ["solve_batched"]

_DAMPING_MAX = 1e6
_DAMPING_MIN = 1e-7


def _check_inputs(problem: IKProblem, q0: np.ndarray, targets_world: np.ndarray):
    q0 = np.asarray(q0, dtype=float)
    targets_world = np.asarray(targets_world, dtype=float)
    if q0.ndim != 2 or q0.shape[1] != problem.n_dof:
        raise IKProblemError(f"q0 must have shape (B, {problem.n_dof}), got {q0.shape}")
    expected = (q0.shape[0], problem.n_targets, 3)
    if targets_world.shape != expected:
        raise IKProblemError(f"targets_world must have shape {expected}, got {targets_world.shape}")
    if not (np.all(np.isfinite(q0)) and np.all(np.isfinite(targets_world))):
        raise IKProblemError("q0 and targets_world must be finite")
    return problem.clip(q0), targets_world


def _cost(problem: IKProblem, points, targets, q, ref, tw) -> tuple[np.ndarray, np.ndarray]:
    """Objective value and tip distances [m] per configuration (``tw``: target weights)."""
    delta = points - targets  # (b, n_targets, 3)
    sq = np.einsum("btk,btk->bt", delta, delta)
    posture = problem.posture_weights * (q - ref)
    cost = np.einsum("bt,bt->b", sq, tw * tw) + np.einsum("bd,bd->b", posture, posture)
    return cost, np.sqrt(sq)


def _damped_solve(jw, grad, diag, free) -> np.ndarray:
    """Solve ``(Jw^T Jw + diag(d)) dq = grad`` over the ``free`` dofs; the others get ``dq = 0``.

    Uses the smaller of the joint-space normal equations (``n x n``) and the task-space system
    ``I + Jw D^-1 Jw^T`` (``m x m``, Woodbury), decided by the problem's shape alone so every row's
    result is independent of the batch it is solved in.  # (b, n_dof)
    """
    batch, rows, n_dof = jw.shape
    if rows < n_dof:
        inv_diag = free / diag  # a zero freezes the dof
        u = inv_diag * grad  # (b, n_dof)
        scaled = jw * inv_diag[:, None, :]  # (b, m, n_dof)
        system = np.matmul(scaled, np.ascontiguousarray(np.swapaxes(jw, 1, 2)))  # (b, m, m)
        np.einsum("bii->bi", system)[...] += 1.0
        y = np.linalg.solve(system, np.matmul(jw, u[..., None]))  # (b, m, 1)
        return u - np.matmul(np.swapaxes(scaled, 1, 2), y)[..., 0]
    jf = jw * free[:, None, :]  # blocked columns out: their rows of the system become diagonal
    hessian = np.matmul(np.ascontiguousarray(np.swapaxes(jf, 1, 2)), jf)  # (b, n_dof, n_dof)
    np.einsum("bii->bi", hessian)[...] += np.where(free, diag, 1.0)
    return np.linalg.solve(hessian, (grad * free)[..., None])[..., 0] * free


def _step(problem: IKProblem, jac, points, targets, q, ref, damping, tw, frozen) -> np.ndarray:
    """Damped Gauss-Newton step with active-set clamping of the joint limits; ``frozen`` dofs
    do not move.  # (b, n_dof)"""
    w = tw[:, :, None]
    jw = (jac * w[..., None]).reshape(len(q), -1, problem.n_dof)  # (b, 3 n_targets, n_dof)
    ew = ((targets - points) * w).reshape(len(q), -1)  # (b, 3 n_targets)
    c2 = problem.posture_weights**2
    grad = np.matmul(ew[:, None, :], jw)[:, 0] - c2 * (q - ref)
    diag = c2 + damping[:, None]  # (b, n_dof)
    at_lower, at_upper = q <= problem.lower + 1e-12, q >= problem.upper - 1e-12
    # first guess of the active set from the gradient, then fix what the step still violates
    blocked = frozen | (at_lower & (grad < 0.0)) | (at_upper & (grad > 0.0))
    dq = _damped_solve(jw, grad, diag, ~blocked)
    blocked |= (at_lower & (dq < 0.0)) | (at_upper & (dq > 0.0))
    rows = np.flatnonzero(((dq != 0.0) & blocked).any(axis=1))
    if rows.size:
        dq[rows] = _damped_solve(jw[rows], grad[rows], diag[rows], ~blocked[rows])
    return dq


def _per_config(value, default, shape: tuple[int, ...], name: str) -> np.ndarray:
    """A per-configuration array of ``shape`` from None (default), a row or the full array."""
    if value is None:
        return np.broadcast_to(np.asarray(default, dtype=np.float64), shape)
    array = np.asarray(value)
    if array.shape == shape[1:]:
        array = np.broadcast_to(array, shape)
    if array.shape != shape:
        raise IKProblemError(f"{name} must have shape {shape} or {shape[1:]}, got {array.shape}")
    return array


def _worst(tip_error: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Largest error over the targets that decide convergence.  # (b,)"""
    return np.where(mask, tip_error, 0.0).max(axis=1)


def solve_batched(
    problem: IKProblem,
    q0: np.ndarray,
    targets_world: np.ndarray,
    *,
    max_iters: int = 100,
    tol: float = 1e-3,
    damping: float = 1e-4,
    step_tol: float = 1e-10,
    stall_window: int = 5,
    stall_rel: float = 1e-2,
    posture_reference: np.ndarray | None = None,
    target_weights: np.ndarray | None = None,
    dof_mask: np.ndarray | None = None,
    converge_mask: np.ndarray | None = None,
) -> IKResult:
    """Solve many IK problems that share one :class:`IKProblem` at once.

    Args:
        problem: Model, optimised joints, tip points, weights and regulariser.
        q0: Initial joint values, dof order [m | rad]; clipped into the limits.  # (B, n_dof)
        targets_world: World target of each tip point [m].  # (B, n_targets, 3)
        max_iters: Most iterations (forward-kinematics evaluations) per configuration.
        tol: A configuration converges when every tip is within this distance [m].
        damping: Initial Levenberg-Marquardt damping [cost units]; adapted per configuration.
        step_tol: A configuration stops when an accepted step is below this (inf-norm) size.
        stall_window: Iterations over which progress is checked.
        stall_rel: A configuration stops (not converged) when its objective fell by less than
            this fraction over the last ``stall_window`` iterations (a local minimum or an
            unreachable target); 0 disables the check.
        posture_reference: per-configuration regulariser reference, overriding the problem's
            (e.g. a simulated trajectory the solution should stay near).  # (B, n_dof)
        target_weights: per-configuration target weights [1/m], overriding the problem's; a
            zero drops a target from that configuration's objective.  # (B, n_targets)
        dof_mask: per-configuration optimised dofs; a False dof stays at its (clipped) ``q0``,
            so one batch can hold configurations that move different joints.  # (B, n_dof)
        converge_mask: targets whose errors decide convergence (default: all); the others
            (e.g. soft orientation aids) still count in the objective.  # (n_targets,) or
            (B, n_targets)

    Returns:
        Final joint values, tip errors [m], iterations and convergence flags, per configuration.
    """
    if min(max_iters, stall_window) < 1 or tol <= 0.0 or min(damping, step_tol, stall_rel) < 0:
        raise IKProblemError(
            "need max_iters >= 1, stall_window >= 1, tol > 0 and damping, step_tol, stall_rel "
            f">= 0; got {max_iters}, {stall_window}, {tol}, {damping}, {step_tol}, {stall_rel}"
        )
    q, targets = _check_inputs(problem, q0, targets_world)
    batch = q.shape[0]
    ref, tw, frozen, cmask = _overrides(
        problem, q, posture_reference, target_weights, dof_mask, converge_mask
    )
    kin = forward_kinematics(problem, q)
    jac = jacobians_from(problem, kin)
    points = kin.points
    cost, tip_error = _cost(problem, points, targets, q, ref, tw)
    iterations = np.ones(batch, dtype=int)
    converged = _worst(tip_error, cmask) < tol
    # working copies of the still-active rows, compacted whenever some finish
    active = np.flatnonzero(~converged)
    w = _Work(
        q[active], targets[active], ref[active], tw[active], frozen[active], cmask[active],
        jac[active], points[active], cost[active], tip_error[active],
        np.full(active.size, max(damping, _DAMPING_MIN)), cost[active].copy(),
    )  # fmt: skip
    result = IKResult(q=q, tip_error=tip_error, iterations=iterations, converged=converged)
    _iterate_active(
        problem, w, active, result, _Stop(max_iters, tol, step_tol, stall_window, stall_rel)
    )
    return result


@dataclass(frozen=True)
class _Stop:
    """solve_batched's stopping settings (see its arguments)."""

    max_iters: int
    tol: float
    step_tol: float
    stall_window: int
    stall_rel: float


def _iterate_active(
    problem: IKProblem, w: _Work, active: np.ndarray, result: IKResult, stop: _Stop
) -> None:
    """Iterates the ``active`` configurations (``w``'s rows) until each is done, writing
    each one's outcome into ``result``'s arrays as it finishes."""
    q, tip_error, iterations, converged = result
    for iteration in range(1, stop.max_iters):
        if active.size == 0:
            break
        iterations[active] += 1
        check_stall = stop.stall_rel > 0.0 and iteration % stop.stall_window == 0
        stall_rel = stop.stall_rel if check_stall else 0.0
        conv, done = _iterate(problem, w, stop.tol, stop.step_tol, stall_rel)
        if done.any():
            rows = active[done]
            q[rows], tip_error[rows], converged[rows] = w.q[done], w.tip_error[done], conv[done]
            keep = ~done
            active = active[keep]
            w = _Work(*(field[keep] for field in w))
    q[active], tip_error[active] = w.q, w.tip_error


class _Work(NamedTuple):
    """Working arrays of the active configurations (row i: the i-th active one)."""

    q: np.ndarray
    targets: np.ndarray
    ref: np.ndarray
    tw: np.ndarray
    frozen: np.ndarray
    cmask: np.ndarray
    jac: np.ndarray
    points: np.ndarray
    cost: np.ndarray
    tip_error: np.ndarray
    lam: np.ndarray
    checkpoint: np.ndarray


def _overrides(problem: IKProblem, q, posture_reference, target_weights, dof_mask, converge_mask):
    """The per-configuration regulariser reference, target weights, frozen dofs and
    convergence targets: the arguments' arrays, or the problem's defaults broadcast."""
    batch = q.shape[0]
    if posture_reference is None:
        ref = np.broadcast_to(problem.posture_reference, q.shape)
    else:
        ref = np.asarray(posture_reference, dtype=np.float64)
        if ref.shape != q.shape:
            raise IKProblemError(f"posture_reference must have shape {q.shape}, got {ref.shape}")
    tw = _per_config(
        target_weights, problem.target_weights, (batch, problem.n_targets), "target_weights"
    )
    if np.any(tw < 0) or not np.all(np.isfinite(tw)):
        raise IKProblemError("target_weights must be finite and >= 0")
    frozen = ~_per_config(dof_mask, True, q.shape, "dof_mask").astype(bool)
    cmask = _per_config(converge_mask, True, (batch, problem.n_targets), "converge_mask")
    return ref, tw, frozen, cmask.astype(bool)


def _iterate(
    problem: IKProblem, w: _Work, tol: float, step_tol: float, stall_rel: float
) -> tuple[np.ndarray, np.ndarray]:
    """One Levenberg-Marquardt iteration of the active rows, updating ``w`` in place.

    ``stall_rel`` > 0 also checks this iteration's progress against ``w.checkpoint``.
    Returns which rows converged and which are done (converged or stopped).  # (b,), (b,)
    """
    dq = _step(problem, w.jac, w.points, w.targets, w.q, w.ref, w.lam, w.tw, w.frozen)
    q_try = np.where(w.frozen, w.q, problem.clip(w.q + dq))
    kin_try = forward_kinematics(problem, q_try)
    cost_try, err_try = _cost(problem, kin_try.points, w.targets, q_try, w.ref, w.tw)
    accept = cost_try < w.cost
    step_size = np.abs(q_try - w.q).max(axis=1)
    w.lam[:] = np.where(accept, np.maximum(w.lam / 3.0, _DAMPING_MIN), w.lam * 5.0)
    conv = accept & (_worst(err_try, w.cmask) < tol)
    stalled = (accept & (step_size < step_tol)) | (w.lam > _DAMPING_MAX)
    w.q[accept] = q_try[accept]
    w.points[accept] = kin_try.points[accept]
    w.cost[accept] = cost_try[accept]
    w.tip_error[accept] = err_try[accept]
    if stall_rel > 0.0:
        stalled |= w.cost > (1.0 - stall_rel) * w.checkpoint
        w.checkpoint[:] = w.cost
    done = conv | stalled
    moved = accept & ~done  # rows that go on from a new point need its Jacobian
    if moved.any():
        w.jac[moved] = jacobians_from(
            problem, kin_try._replace(**{k: v[moved] for k, v in kin_try._asdict().items()})
        )
    return conv, done
