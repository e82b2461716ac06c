"""Batched forward kinematics and analytic point Jacobians from a MuJoCo kinematic tree.

The recursion follows ``mj_kinematics``: a body's frame is its parent's frame composed with
``(body_pos, body_quat)``, then each of its joints in order: a slide translates along its world
axis by ``q - qpos0``, a hinge rotates by ``q - qpos0`` about its axis through its anchor
``jnt_pos``. The pass follows the problem's :class:`~stages.ik.plan.Plan` (only the bodies on
the paths from the world to the tip points, one level per tree depth: every finger at once).
Internally every array is batch-last (the batch axis innermost and contiguous, so each
operation is one long vector loop) and the hinge rotations of all joints are built in one step
before the levels are composed; the public arrays carry a leading batch axis ``B``.

Every row's arithmetic is independent of the batch it is computed in (bit for bit): the small
3x3 products are written out as elementwise multiplies and adds in a fixed order (``_matmul3``)
rather than ``np.einsum``, whose loop (and so its summation order) depends on the operand
shapes; e.g. with a batch of one it sums ``(a0 + a2) + a1``, with more ``(a0 + a1) + a2``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from stages.ik.plan import BALL, HINGE, SLIDE, JointGroup, Plan, Terms, plan_of
from stages.ik.problem import IKProblem, IKProblemError

__all__ = ["Kinematics", "forward_kinematics", "forward_points", "point_jacobians"]


class Kinematics(NamedTuple):
    """World quantities of one batched forward-kinematics pass.

    Attributes:
        points: World positions of the tip points [m].  # (B, n_targets, 3)
        axes: World axes of the optimised joints.  # (B, n_dof, 3)
        anchors: World anchors of the optimised joints [m].  # (B, n_dof, 3)
    """

    points: np.ndarray
    axes: np.ndarray
    anchors: np.ndarray


def _check_q(problem: IKProblem, q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    if q.ndim != 2 or q.shape[1] != problem.n_dof:
        raise IKProblemError(f"q must have shape (B, {problem.n_dof}), got {q.shape}")
    return q


def forward_kinematics(problem: IKProblem, q: np.ndarray) -> Kinematics:
    """Tip points and optimised-joint axes/anchors for a batch of configurations.

    Args:
        problem: The IK problem (model, optimised joints, tip points).
        q: Optimised joint values, dof order [m | rad].  # (B, n_dof)

    Returns:
        World points, joint axes and joint anchors.
    """
    q = _check_q(problem, q)
    plan = plan_of(problem)
    points, axes, anchors = _forward_last(plan, q)
    dofs = plan.dof_rows
    return Kinematics(
        points=np.ascontiguousarray(points.transpose(2, 0, 1)),
        axes=np.ascontiguousarray(axes.transpose(2, 0, 1)[:, dofs]),
        anchors=np.ascontiguousarray(anchors.transpose(2, 0, 1)[:, dofs]),
    )


def _forward_last(plan: Plan, q: np.ndarray):
    """The forward pass with the batch axis last: every elementwise operation then runs over
    contiguous batch vectors (a trailing axis of 3 makes NumPy's inner loops short and slow).

    Returns:
        points (n_targets, 3, B); axes and anchors (J + 1, 3, B) of every hinge/slide joint in
        the plan's joint-row order, then a zero row (``plan.dof_rows`` picks the dofs' rows).
    """
    batch, n_dof = q.shape
    n_joints = len(plan.joint_values)
    axes = np.zeros((n_joints + 1, 3, batch))  # the last row stays zero (dofs off every path)
    anchors = np.zeros((n_joints + 1, 3, batch))
    world = len(plan.bodies)
    frame_pos = np.zeros((world + 1, 3, batch))  # level by level; the last frame is the world
    frame_rot = np.zeros((world + 1, 3, 3, batch))
    frame_rot[world] = np.eye(3)[..., None]
    values = np.empty((n_dof + plan.fixed_values.size, batch))
    values[:n_dof] = q.T
    values[n_dof:] = plan.fixed_values[:, None]
    angle = values[plan.joint_values] - plan.joint_qpos0[:, None]  # (J, B) [rad | m]
    # every hinge at once: Rot(a, t) = I + sin(t) [a]x + (1 - cos(t)) [a]x^2  # (J, 3, 3, B)
    rodrigues = plan.rodrigues[..., None]
    joint_rot = rodrigues[:, 1] * np.sin(angle)[:, None, None]
    joint_rot += rodrigues[:, 0]
    joint_rot += rodrigues[:, 2] * (1.0 - np.cos(angle))[:, None, None]
    for level in plan.levels:
        parent_rot = frame_rot[level.parent_frames]  # (k, 3, 3, B), a view if consecutive
        pos = _offset(frame_pos[level.parent_frames], parent_rot, level.pos_terms)
        rot = parent_rot if level.rot_is_identity else _compose(parent_rot, level.rot)
        if not all(group.whole for group in level.groups):
            pos, rot = pos.copy(), rot.copy()  # updated in place: no views of parent frames
        for group in level.groups:
            pos, rot = _apply_group(group, angle, joint_rot, pos, rot, axes, anchors)
        frame_pos[level.frames] = pos
        frame_rot[level.frames] = rot
    frames = plan.target_frames
    points = _offset(frame_pos[frames], frame_rot[frames], plan.target_terms)
    return points, axes, anchors


def _matmul3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a @ b`` over axes 1-2 of (broadcasting) stacks of 3x3 matrices, batch last:
    (k, 3, 3, B) and (k, 3, 3, B or 1) -> (k, 3, 3, B).

    Summed as ``(a0 b0 + a1 b1) + a2 b2`` by elementwise ufuncs, which round every element
    the same way whatever the shapes, so a row's result never depends on its batch (unlike
    ``np.einsum``, whose loop order, and so summation order, follows the operand shapes).
    """
    out = a[:, :, 0, None] * b[:, None, 0]
    term = np.multiply(a[:, :, 1, None], b[:, None, 1])
    out += term
    out += np.multiply(a[:, :, 2, None], b[:, None, 2], out=term)
    return out


def _apply(rot: np.ndarray, terms: Terms) -> np.ndarray:
    """Rotate one constant vector per frame, given as its :data:`~stages.ik.plan.Terms`:
    (k, 3, 3, B) -> (k, 3, B). Summed in column order as :func:`_matmul3` sums: only the zero
    terms are left out (and a unit column is taken as it is), which changes no value."""
    out, owned = None, False
    for j, coef in terms:
        term = rot[:, :, j] if coef is None else rot[:, :, j] * coef
        if out is None:
            out, owned = term, coef is not None
        elif owned:
            out += term
        else:
            out, owned = out + term, True
    return out


def _offset(origin: np.ndarray, rot: np.ndarray, terms: Terms) -> np.ndarray:
    """``origin + rot @ v`` for constant vectors ``v`` (as their terms).  # (k, 3, B)"""
    return origin + _apply(rot, terms) if terms else origin


def _compose(rot: np.ndarray, mat: np.ndarray) -> np.ndarray:
    """``rot @ mat`` per frame: (k, 3, 3, B) and constant (k, 3, 3) -> (k, 3, 3, B)."""
    return _matmul3(rot, mat[..., None])


def _apply_group(group: JointGroup, angle, joint_rot, pos, rot, axes, anchors):
    """Compose one joint group onto its bodies' frames (as ``mj_kinematics``).

    Returns:
        The level's updated frame origins (k, 3, B) and rotations (k, 3, 3, B); a group that
        spans the whole level replaces them, any other updates its rows in place.
    """
    r = rot if group.whole else rot[group.local]  # (g, 3, 3, B)
    p = pos if group.whole else pos[group.local]  # (g, 3, B)
    anchor = _offset(p, r, group.pos_terms)
    rows = slice(group.start, group.start + len(group.local))
    if group.kind != BALL:
        axis_world = _apply(r, group.axis_terms)  # (g, 3, B)
        axes[rows] = axis_world
        anchors[rows] = anchor
    if group.kind == SLIDE:
        p = p + axis_world * angle[rows, None]
    else:
        if group.kind == HINGE:
            r = _matmul3(r, joint_rot[rows])
        else:
            r = _compose(r, group.fixed_rot)
        if group.pos_terms:
            p = anchor - _apply(r, group.pos_terms)
    if group.whole:
        return p, r
    pos[group.local], rot[group.local] = p, r
    return pos, rot


def forward_points(problem: IKProblem, q: np.ndarray) -> np.ndarray:
    """World positions of the tip points.

    Args:
        problem: The IK problem.
        q: Optimised joint values, dof order [m | rad].  # (B, n_dof)

    Returns:
        Tip points in world coordinates [m].  # (B, n_targets, 3)
    """
    return forward_kinematics(problem, q).points


def jacobians_from(problem: IKProblem, kin: Kinematics) -> np.ndarray:
    """Position Jacobians of the tip points from one forward-kinematics pass.

    Returns:
        d(point)/d(q) [m/rad | 1].  # (B, n_targets, 3, n_dof)
    """
    plan = plan_of(problem)
    # hinge column: axis x (p - anchor) = axis x p + anchor x axis; slide column: axis
    u, w = np.swapaxes(kin.anchors, 1, 2), np.swapaxes(kin.axes, 1, 2)  # (B, 3, n_dof)
    moment = np.empty(u.shape)  # anchor x axis, written out (np.cross is slow on small arrays)
    moment[:, 0] = u[:, 1] * w[:, 2] - u[:, 2] * w[:, 1]
    moment[:, 1] = u[:, 2] * w[:, 0] - u[:, 0] * w[:, 2]
    moment[:, 2] = u[:, 0] * w[:, 1] - u[:, 1] * w[:, 0]
    constant = np.where(plan.hinge, moment, w)  # (B, 3, n_dof)
    a = np.where(plan.hinge, w, 0.0)[:, None]  # (B, 1, 3, n_dof)
    p = kin.points[..., None]  # (B, n_targets, 3, 1)
    jac = np.empty((len(p), problem.n_targets, 3, problem.n_dof))
    term = np.empty((len(p), problem.n_targets, problem.n_dof))
    for k, (i, j) in enumerate(((1, 2), (2, 0), (0, 1))):  # (axis x p)_k = a_i p_j - a_j p_i
        np.multiply(a[:, :, i], p[:, :, j], out=jac[:, :, k])
        jac[:, :, k] -= np.multiply(a[:, :, j], p[:, :, i], out=term)
    jac += constant[:, None]
    jac *= plan.ancestor[None, :, None, :]
    return jac


def point_jacobians(problem: IKProblem, q: np.ndarray) -> np.ndarray:
    """Analytic position Jacobians of the tip points.

    Args:
        problem: The IK problem.
        q: Optimised joint values, dof order [m | rad].  # (B, n_dof)

    Returns:
        d(point)/d(q) [m/rad | 1].  # (B, n_targets, 3, n_dof)
    """
    return jacobians_from(problem, forward_kinematics(problem, q))
