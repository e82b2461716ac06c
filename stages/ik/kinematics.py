"""Batched forward kinematics and analytic point Jacobians from a MuJoCo kinematic tree.

The recursion follows ``mj_kinematics``: a body's frame is its parent's frame composed with
``(body_pos, body_quat)``, then each of its joints in order: a slide translates along its world
axis by ``q - qpos0``, a hinge rotates by ``q - qpos0`` about its axis through its anchor
``jnt_pos``. The pass follows the problem's :class:`~stages.ik.plan.Plan` (only the bodies on
the paths from the world to the tip points, one level per tree depth: every finger at once).
Internally every array is batch-last (the batch axis innermost and contiguous, so each
operation is one long vector loop) and the hinge rotations of all joints are built in one step
before the levels are composed; the public arrays carry a leading batch axis ``B``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from stages.ik.plan import BALL, HINGE, SLIDE, JointGroup, Plan, plan_of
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
    points, axes, anchors = _forward_last(plan_of(problem), q)
    return Kinematics(
        points=np.ascontiguousarray(points.transpose(2, 0, 1)),
        axes=np.ascontiguousarray(axes.transpose(2, 0, 1)),
        anchors=np.ascontiguousarray(anchors.transpose(2, 0, 1)),
    )


def _forward_last(plan: Plan, q: np.ndarray):
    """The forward pass with the batch axis last: every elementwise operation then runs over
    contiguous batch vectors (a trailing axis of 3 makes NumPy's inner loops short and slow).

    Returns:
        points (n_targets, 3, B), axes (n_dof, 3, B), anchors (n_dof, 3, B).
    """
    batch, n_dof = q.shape
    axes = np.zeros((n_dof, 3, batch))
    anchors = np.zeros((n_dof, 3, batch))
    n_slots = len(plan.bodies)
    frame_pos = np.zeros((n_slots + 1, 3, batch))  # the last slot is the world
    frame_rot = np.zeros((n_slots + 1, 3, 3, batch))
    frame_rot[n_slots] = np.eye(3)[..., None]
    values = np.empty((n_dof + plan.fixed_values.size, batch))
    values[:n_dof] = q.T
    values[n_dof:] = plan.fixed_values[:, None]
    angle = values[plan.joint_values] - plan.joint_qpos0[:, None]  # (J, B) [rad | m]
    coef = np.empty((len(angle), 3, batch))  # Rot(a, t) = I + sin(t) [a]x + (1 - cos(t)) [a]x^2
    coef[:, 0] = 1.0
    np.sin(angle, out=coef[:, 1])
    np.cos(angle, out=coef[:, 2])
    np.subtract(1.0, coef[:, 2], out=coef[:, 2])
    joint_rot = np.einsum("jnkl,jnb->jklb", plan.rodrigues, coef)  # (J, 3, 3, B) every hinge
    for level in plan.levels:
        parent_rot = frame_rot[level.parents]  # (k, 3, 3, B)
        pos = frame_pos[level.parents] + _apply(parent_rot, level.pos)
        rot = parent_rot if level.rot_is_identity else _compose(parent_rot, level.rot)
        for group in level.groups:
            pos, rot = _apply_group(group, angle, joint_rot, pos, rot, axes, anchors)
        frame_pos[level.slots] = pos
        frame_rot[level.slots] = rot
    points = frame_pos[plan.target_slots] + _apply(frame_rot[plan.target_slots], plan.target_local)
    return points, axes, anchors


def _apply(rot: np.ndarray, vec: np.ndarray) -> np.ndarray:
    """Rotate one constant vector per frame: (k, 3, 3, B) and (k, 3) -> (k, 3, B)."""
    return np.einsum("kijb,kj->kib", rot, vec)


def _compose(rot: np.ndarray, mat: np.ndarray) -> np.ndarray:
    """``rot @ mat`` per frame: (k, 3, 3, B) and constant (k, 3, 3) -> (k, 3, 3, B)."""
    return np.einsum("kijb,kjl->kilb", rot, mat)


def _apply_group(group: JointGroup, angle, joint_rot, pos, rot, axes, anchors):
    """Compose one joint group onto its bodies' frames (as ``mj_kinematics``).

    Returns:
        The level's updated frame origins (k, 3, B) and rotations (k, 3, 3, B); a group that
        spans the whole level replaces them, any other updates its rows in place.
    """
    r = rot if group.whole else rot[group.local]  # (g, 3, 3, B)
    p = pos if group.whole else pos[group.local]  # (g, 3, B)
    anchor = p + _apply(r, group.pos) if group.has_offset else p
    rows = slice(group.start, group.start + len(group.local))
    if group.kind != BALL:
        axis_world = _apply(r, group.axis)  # (g, 3, B)
        if group.all_optimised:
            axes[group.columns] = axis_world
            anchors[group.columns] = anchor
        else:
            optimised = group.columns >= 0
            axes[group.columns[optimised]] = axis_world[optimised]
            anchors[group.columns[optimised]] = anchor[optimised]
    if group.kind == SLIDE:
        p = p + axis_world * angle[rows, None]
    else:
        if group.kind == HINGE:
            r = np.einsum("gijb,gjlb->gilb", r, joint_rot[rows])
        else:
            r = _compose(r, group.fixed_rot)
        if group.has_offset:
            p = anchor - _apply(r, group.pos)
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
    hinge = plan.hinge[:, None]
    cross_axes = np.where(hinge, kin.axes, 0.0)  # (B, n_dof, 3)
    constant = np.where(hinge, np.cross(kin.anchors, kin.axes), kin.axes)  # (B, n_dof, 3)
    a = np.swapaxes(cross_axes, 1, 2)[:, None]  # (B, 1, 3, n_dof)
    p = kin.points[..., None]  # (B, n_targets, 3, 1)
    jac = np.empty((len(p), problem.n_targets, 3, problem.n_dof))
    jac[:, :, 0] = a[:, :, 1] * p[:, :, 2] - a[:, :, 2] * p[:, :, 1]
    jac[:, :, 1] = a[:, :, 2] * p[:, :, 0] - a[:, :, 0] * p[:, :, 2]
    jac[:, :, 2] = a[:, :, 0] * p[:, :, 1] - a[:, :, 1] * p[:, :, 0]
    jac += np.swapaxes(constant, 1, 2)[:, None]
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
