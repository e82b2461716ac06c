"""Batched solver and mink reference solver on identical targets."""

import numpy as np
import pytest

from stages.ik import forward_points, solve_batched, solve_mink
from tests.stages.ik.hand_model import make_problem, random_q

TOL = 1e-3  # [m]


def _reachable(problem, seed, batch):
    """Targets from FK of random feasible q, and a common start pose (the posture reference)."""
    rng = np.random.default_rng(seed)
    q_true = random_q(problem, rng, batch, margin=0.05)
    targets = forward_points(problem, q_true)
    q0 = np.tile(problem.clip(problem.posture_reference), (batch, 1))
    return q_true, targets, q0


def _within_limits(problem, q, slack=1e-9):
    return np.all(q >= problem.lower - slack) and np.all(q <= problem.upper + slack)


def test_batched_reaches_reachable_targets(problem):
    _, targets, q0 = _reachable(problem, seed=0, batch=64)
    result = solve_batched(problem, q0, targets, max_iters=100, tol=TOL)
    assert result.q.shape == (64, problem.n_dof)
    assert result.tip_error.shape == (64, problem.n_targets)
    assert result.converged.mean() >= 0.95
    errors = np.linalg.norm(forward_points(problem, result.q) - targets, axis=-1)
    np.testing.assert_allclose(errors, result.tip_error, atol=1e-12)  # reported error is real
    assert np.all(errors[result.converged] < TOL)
    assert _within_limits(problem, result.q)


def test_batched_and_mink_agree_on_identical_targets(problem, model):
    _, targets, q0 = _reachable(problem, seed=1, batch=6)
    batched = solve_batched(problem, q0, targets, max_iters=100, tol=TOL)
    for b in range(len(q0)):
        ref = solve_mink(problem, q0[b], targets[b], max_iters=200, tol=TOL)
        assert ref.converged and batched.converged[b], b
        assert ref.tip_error.max() < TOL and batched.tip_error[b].max() < TOL
        assert _within_limits(problem, ref.q, slack=1e-6)
        mink_points = forward_points(problem, ref.q[None])[0]
        np.testing.assert_allclose(
            np.linalg.norm(mink_points - targets[b], axis=-1), ref.tip_error, atol=1e-9
        )


def test_batched_and_mink_reach_the_same_optimum(model):
    """Run to a stationary point of the shared objective from a nearby start: same q."""
    problem = make_problem(model, posture=0.05)
    rng = np.random.default_rng(4)
    q_true = random_q(problem, rng, 3, margin=0.3)
    targets = forward_points(problem, q_true)
    q0 = q_true + rng.normal(0.0, 0.05, size=q_true.shape)
    batched = solve_batched(
        problem, q0, targets, max_iters=200, tol=1e-12, step_tol=1e-12, stall_rel=0.0
    )
    for b in range(len(q0)):
        ref = solve_mink(problem, q0[b], targets[b], max_iters=60, tol=1e-12)
        np.testing.assert_allclose(batched.q[b], ref.q, atol=1e-6)
        np.testing.assert_allclose(batched.tip_error[b], ref.tip_error, atol=1e-7)
    assert not batched.converged.any()  # tol 1e-12 is below the regularised optimum's error


def test_unreachable_targets_are_not_converged(problem):
    _, targets, q0 = _reachable(problem, seed=2, batch=4)
    targets[1:3, 0] += np.array([2.0, 0.0, 0.0])  # 2 m beyond any reach
    batched = solve_batched(problem, q0, targets, max_iters=60, tol=TOL)
    assert list(batched.converged) == [True, False, False, True]
    assert np.all(batched.tip_error[1:3, 0] > 1.0)
    assert _within_limits(problem, batched.q)
    ref = solve_mink(problem, q0[1], targets[1], max_iters=30, tol=TOL)
    assert not ref.converged and ref.iterations == 30 and ref.tip_error[0] > 1.0
    assert _within_limits(problem, ref.q, slack=1e-6)


def test_mink_keeps_fixed_joints(problem, model):
    _, targets, q0 = _reachable(problem, seed=3, batch=1)
    ref = solve_mink(problem, q0[0], targets[0], max_iters=100, tol=TOL)
    assert ref.converged
    np.testing.assert_allclose(problem.full_qpos(ref.q)[:7], model.qpos0[:7])


def test_batched_is_deterministic_and_batch_independent(problem):
    _, targets, q0 = _reachable(problem, seed=5, batch=12)
    first = solve_batched(problem, q0, targets, max_iters=50, tol=TOL)
    second = solve_batched(problem, q0, targets, max_iters=50, tol=TOL)
    for a, b in zip(first, second, strict=True):
        np.testing.assert_array_equal(a, b)
    alone = solve_batched(problem, q0[4:5], targets[4:5], max_iters=50, tol=TOL)
    for a, b in zip(alone, first, strict=True):  # bit for bit (test_batch_independence.py)
        np.testing.assert_array_equal(a[0], b[4])


def test_solvers_reject_bad_shapes(problem):
    with pytest.raises(ValueError, match="targets_world must have shape"):
        solve_batched(problem, np.zeros((2, problem.n_dof)), np.zeros((2, 1, 3)))
    with pytest.raises(ValueError, match="q0 must have shape"):
        solve_mink(problem, np.zeros(2), np.zeros((problem.n_targets, 3)))


@pytest.mark.parametrize("rows", [9, 40])  # task space smaller / larger than the joint space
def test_damped_step_solves_the_restricted_system(rows):
    """Both branches of the step solve (Jw^T Jw + D) dq = g over the free dofs only."""
    from stages.ik.batched import _damped_solve

    rng = np.random.default_rng(7)
    batch, n_dof = 5, 20
    jw = rng.normal(size=(batch, rows, n_dof))
    grad = rng.normal(size=(batch, n_dof))
    diag = 10.0 ** rng.uniform(-6, 0, size=(batch, n_dof))
    free = rng.uniform(size=(batch, n_dof)) > 0.3
    dq = _damped_solve(jw, grad, diag, free)
    for b in range(batch):
        f = free[b]
        hessian = jw[b][:, f].T @ jw[b][:, f] + np.diag(diag[b, f])
        np.testing.assert_allclose(dq[b, f], np.linalg.solve(hessian, grad[b, f]), rtol=1e-8)
        assert np.all(dq[b, ~f] == 0.0)
    alone = _damped_solve(jw[2:3], grad[2:3], diag[2:3], free[2:3])
    np.testing.assert_array_equal(alone[0], dq[2])  # a row's step does not depend on the batch
