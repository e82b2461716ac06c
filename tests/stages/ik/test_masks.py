"""Per-configuration options of the solvers: target weights, dof mask, convergence mask, and
mink's per-call posture reference."""

import numpy as np
import pytest

from stages.ik import forward_points, solve_batched, solve_mink
from tests.stages.ik.hand_model import random_q


def _case(problem, seed, batch):
    rng = np.random.default_rng(seed)
    targets = forward_points(problem, random_q(problem, rng, batch, margin=0.05))
    q0 = np.tile(problem.clip(problem.posture_reference), (batch, 1))
    return targets, q0


def test_dof_mask_freezes_dofs_and_zero_weights_drop_targets(problem):
    targets, q0 = _case(problem, 7, 4)
    mask = np.ones((4, problem.n_dof), bool)
    mask[1, -2:] = False
    weights = np.tile(problem.target_weights, (4, 1))
    weights[2, 0] = 0.0
    targets[2, 0] += 5.0  # unreachable, but weight 0 and not in the convergence test
    conv = np.ones((4, problem.n_targets), bool)
    conv[2, 0] = False
    res = solve_batched(
        problem,
        q0,
        targets,
        max_iters=100,
        target_weights=weights,
        dof_mask=mask,
        converge_mask=conv,
    )
    np.testing.assert_array_equal(res.q[1, -2:], q0[1, -2:])
    assert res.converged[2] and res.tip_error[2, 0] > 4.0
    # a row alone with the same options gives the same answer (rows stay independent)
    alone = solve_batched(
        problem,
        q0[2:3],
        targets[2:3],
        max_iters=100,
        target_weights=weights[2:3],
        dof_mask=mask[2:3],
        converge_mask=conv[2:3],
    )
    np.testing.assert_array_equal(alone.q[0], res.q[2])


def test_convergence_mask_and_posture_reference_in_both_solvers(problem):
    targets, q0 = _case(problem, 8, 2)
    conv = np.ones(problem.n_targets, bool)
    conv[0] = False
    targets[:, 0] += 3.0  # only the masked-out target is unreachable
    weights = problem.target_weights.copy()
    weights[0] = 1e-3
    res = solve_batched(
        problem, q0, targets, max_iters=100, converge_mask=conv, target_weights=weights
    )
    assert res.converged.all()
    none = np.zeros(problem.n_targets, bool)
    a = solve_mink(problem, q0[0], targets[0], max_iters=20, converge_mask=none)
    assert a.converged and a.iterations == 0  # no target decides: converged at the start
    assert not solve_mink(problem, q0[0], targets[0], max_iters=20, converge_mask=conv).converged
    goal, _ = _case(problem, 10, 1)
    ref = problem.posture_reference + 0.05
    b = solve_mink(problem, q0[0], goal[0], max_iters=30, tol=1e-12, posture_reference=ref)
    c = solve_mink(problem, q0[0], goal[0], max_iters=30, tol=1e-12)
    assert not np.allclose(b.q, c.q, atol=1e-6)  # the per-call reference is used ...
    d = solve_mink(problem, q0[0], goal[0], max_iters=30, tol=1e-12)
    np.testing.assert_allclose(c.q, d.q)  # ... and does not leak into later calls


def test_bad_mask_shapes_raise(problem):
    targets, q0 = _case(problem, 9, 2)
    with pytest.raises(ValueError, match="dof_mask must have shape"):
        solve_batched(problem, q0, targets, dof_mask=np.ones(3, bool))
    with pytest.raises(ValueError, match="converge_mask must have shape"):
        solve_mink(problem, q0[0], targets[0], converge_mask=np.ones(1, bool))
