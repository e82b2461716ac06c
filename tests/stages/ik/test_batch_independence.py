"""Every row of the batched kinematics and solver is bit for bit independent of its batch.

The contacts stage relies on it (its chunking must not change a result), and a long solve turns
a last-bit difference in one step into a different answer. Each row is computed alone and
inside batches of several sizes at several positions, with other rows around it that finish
earlier or later (so the active set shrinks differently around it), and compared with
``np.array_equal``.
"""

import numpy as np
import pytest

from stages.ik import (
    IKProblem,
    TipTarget,
    forward_kinematics,
    forward_points,
    point_jacobians,
    solve_batched,
)
from stages.ik.kinematics import jacobians_from
from tests.stages.ik.hand_model import FINGER_TIPS, hand_joint_names, random_q

POOL = 48  # candidate rows; the rows under test are the first ROWS of them
ROWS = 10
# (batch size, positions of the tested rows in it): the head, the middle and the tail of
# batches whose sizes straddle the SIMD widths (2, 4, 8 doubles)
LAYOUTS = ((2, (0, 1)), (3, (1, 2)), (7, (0, 3, 6)), (9, (4, 8)), (40, (0, 17, 31, 39)))
SOLVE = {"max_iters": 150, "tol": 5e-4, "stall_rel": 0.0, "step_tol": 0.0}  # long solves


def _batches(rng):
    """Index batches into the pool that place every tested row at several positions."""
    out = []
    for size, positions in LAYOUTS:
        for start in range(0, ROWS, len(positions)):
            rows = list(range(start, min(start + len(positions), ROWS)))
            others = rng.permutation(np.arange(ROWS, POOL))[: size - len(rows)]
            idx = np.empty(size, dtype=int)
            free = [p for p in range(size) if p not in positions[: len(rows)]]
            idx[list(positions[: len(rows)])] = rows
            idx[free] = others
            out.append(idx)
    return out


@pytest.fixture(scope="module")
def wide_problem(model):
    """More target rows (3 x 7) than dofs (17): the solver's joint-space branch."""
    names = hand_joint_names(model)
    targets = [TipTarget("site", model.site(n).id) for n in FINGER_TIPS]
    targets += [
        TipTarget("body", model.body(b).id, np.array([0.002, -0.001, 0.01]))
        for b in ("ff2", "mf2", "th1", "palm")
    ]
    return IKProblem(
        model=model,
        qpos_indices=sorted(model.jnt_qposadr[[model.joint(n).id for n in names]]),
        targets=tuple(targets),
        posture_weights=np.full(len(names), 2e-3),
    )


def _case(problem, seed):
    """Start poses near the reference; targets reachable, slightly or far out of reach."""
    rng = np.random.default_rng(seed)
    q0 = problem.clip(problem.posture_reference + rng.normal(0.0, 0.15, (POOL, problem.n_dof)))
    targets = forward_points(problem, random_q(problem, rng, POOL, margin=0.05))
    kind = rng.integers(0, 3, POOL)  # 0 reachable, 1 a few cm out, 2 far out (never converges)
    targets[kind == 1, 0] += rng.normal(0.0, 0.05, (np.sum(kind == 1), 3))
    targets[kind == 2, -1] += np.array([0.0, 0.0, 1.5])
    return q0, targets


@pytest.mark.parametrize("which", ["problem", "wide_problem"])
def test_kinematics_rows_do_not_depend_on_the_batch(which, request):
    problem = request.getfixturevalue(which)
    q = random_q(problem, np.random.default_rng(11), POOL)
    kin = forward_kinematics(problem, q)
    jac = jacobians_from(problem, kin)
    for b in range(ROWS):
        alone = forward_kinematics(problem, q[b : b + 1])
        for name, full in kin._asdict().items():
            assert np.array_equal(getattr(alone, name)[0], full[b]), (name, b)
        assert np.array_equal(point_jacobians(problem, q[b : b + 1])[0], jac[b]), b
    for idx in _batches(np.random.default_rng(12)):
        part = forward_kinematics(problem, q[idx])
        for name, full in kin._asdict().items():
            assert np.array_equal(getattr(part, name), full[idx]), (name, len(idx))
        assert np.array_equal(jacobians_from(problem, part), jac[idx]), len(idx)


def _solve(problem, q0, targets, idx, extra):
    kw = {k: v[idx] for k, v in extra.items()}
    return solve_batched(problem, q0[idx], targets[idx], **SOLVE, **kw)


@pytest.mark.parametrize("which", ["problem", "wide_problem"])
def test_solver_rows_do_not_depend_on_the_batch(which, request):
    """Long solves (150 iterations, no stall exit) alone and in every batch layout, on both
    branches of the step solve (task space: ``problem``, joint space: ``wide_problem``)."""
    problem = request.getfixturevalue(which)
    q0, targets = _case(problem, seed=13)
    rng = np.random.default_rng(14)
    # per-row options as the contacts stage uses them: frozen dofs and dropped targets
    dof_mask = np.ones(q0.shape, dtype=bool)
    dof_mask[1::3] = rng.uniform(size=dof_mask[1::3].shape) > 0.2
    weights = np.tile(problem.target_weights, (POOL, 1)) * (rng.uniform(size=(POOL, 1)) + 0.5)
    weights[2::4, 1] = 0.0
    extra = {"dof_mask": dof_mask, "target_weights": weights}
    alone = [_solve(problem, q0, targets, [b], extra) for b in range(ROWS)]
    iterations = np.array([a.iterations[0] for a in alone])
    # the layouts test something: rows stop at different times, some never converge
    assert len(set(iterations.tolist())) >= 3 and np.any(iterations == SOLVE["max_iters"])
    assert any(a.converged[0] for a in alone)
    for idx in _batches(rng):
        res = _solve(problem, q0, targets, idx, extra)
        for pos, b in enumerate(idx):
            if b >= ROWS:
                continue
            for field in ("q", "tip_error", "iterations", "converged"):
                got, want = getattr(res, field)[pos], getattr(alone[b], field)[0]
                assert np.array_equal(got, want), (field, b, len(idx), pos)


def test_solver_rows_with_the_stall_exit_do_not_depend_on_the_batch(problem):
    """The default stall and step exits decide per row as well."""
    q0, targets = _case(problem, seed=15)
    kw = {"max_iters": 150, "tol": 1e-4}
    full = solve_batched(problem, q0, targets, **kw)
    assert len(set(full.iterations.tolist())) >= 3
    for b in range(ROWS):
        alone = solve_batched(problem, q0[b : b + 1], targets[b : b + 1], **kw)
        for got, want in zip(alone, full, strict=True):
            assert np.array_equal(got[0], want[b]), b
