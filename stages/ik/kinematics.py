"""Batched forward kinematics and analytic point Jacobians from a MuJoCo kinematic tree.

The recursion follows ``mj_kinematics``: a body's frame is its parent's frame composed with
``(body_pos, body_quat)``, then each of its joints in order: a slide translates along its world
axis by ``q - qpos0``, a hinge rotates by ``q - qpos0`` about its axis through its anchor
``jnt_pos``. Only the bodies on the paths from the world to the tip points are visited; joints
that are not optimised use ``problem.fixed_qpos``. Bodies at one tree depth are processed
together (every finger at once), with elementwise 3x3 algebra (NumPy's stacked matmul is slow
for 3x3 blocks). All arrays carry a leading batch axis ``B``.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass
from typing import NamedTuple

import mujoco
import numpy as np

from stages.ik.problem import IKProblem, IKProblemError

__all__ = ["Kinematics", "forward_kinematics", "forward_points", "point_jacobians"]

_HINGE = int(mujoco.mjtJoint.mjJNT_HINGE)
_SLIDE = int(mujoco.mjtJoint.mjJNT_SLIDE)
_BALL = int(mujoco.mjtJoint.mjJNT_BALL)
_FREE = int(mujoco.mjtJoint.mjJNT_FREE)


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


@dataclass(frozen=True)
class _Joint:
    type: int
    axis: np.ndarray  # (3,)
    pos: np.ndarray  # (3,)
    column: int  # column in q, or -1 when fixed
    value: np.ndarray  # fixed qpos slice (joint width)
    qpos0: float
    has_offset: bool  # anchor jnt_pos is not the body origin
    skew: np.ndarray  # (3, 3) cross-product matrix of the axis
    skew2: np.ndarray  # (3, 3) its square


@dataclass(frozen=True)
class _Body:
    parent_slot: int  # slot of the parent in the plan, -1 for the world
    pos: np.ndarray  # (3,)
    rot: np.ndarray  # (3, 3)
    joints: tuple[_Joint, ...]


@dataclass(frozen=True)
class _JointGroup:
    """Joints that act at once: the same joint slot of bodies at one tree depth, one kind."""

    kind: int  # _HINGE, _SLIDE or _BALL (fixed)
    local: np.ndarray  # (g,) index of each joint's body within its level
    axis: np.ndarray  # (g, 3)
    pos: np.ndarray  # (g, 3) anchor in the body frame [m]
    has_offset: bool
    value_index: np.ndarray  # (g,) column of q_ext (q, then the fixed values) of each joint
    qpos0: np.ndarray  # (g,)
    columns: np.ndarray  # (g,) column in q of optimised joints, -1 for fixed ones
    skew: np.ndarray  # (g, 3, 3) cross-product matrices of the axes
    skew2: np.ndarray  # (g, 3, 3)
    fixed_rot: np.ndarray  # (g, 3, 3) rotation of a fixed ball joint


@dataclass(frozen=True)
class _Level:
    slots: np.ndarray  # (k,) plan slots of the bodies at this depth
    parents: np.ndarray  # (k,) plan slots of their parents (the world is the last slot)
    pos: np.ndarray  # (k, 3) body_pos [m]
    rot: np.ndarray  # (k, 3, 3) body_quat as a matrix
    rot_is_identity: bool
    groups: tuple[_JointGroup, ...]


@dataclass(frozen=True)
class _Plan:
    bodies: tuple[_Body, ...]
    levels: tuple[_Level, ...]
    fixed_values: np.ndarray  # (n_fixed,) values of the fixed hinge/slide joints
    target_slots: np.ndarray  # (n_targets,) plan slot of each target's body
    target_local: np.ndarray  # (n_targets, 3) point in its body frame [m]
    hinge: np.ndarray  # (n_dof,) bool
    ancestor: np.ndarray  # (n_targets, n_dof) bool: dof moves the target


_PLANS: weakref.WeakKeyDictionary[IKProblem, _Plan] = weakref.WeakKeyDictionary()


def _quat_to_mat(quat: np.ndarray) -> np.ndarray:
    mat = np.empty(9)
    mujoco.mju_quat2Mat(mat, np.asarray(quat, dtype=float))
    return mat.reshape(3, 3)


def _plan(problem: IKProblem) -> _Plan:
    plan = _PLANS.get(problem)
    if plan is None:
        plan = _build_plan(problem)
        _PLANS[problem] = plan
    return plan


def _build_plan(problem: IKProblem) -> _Plan:
    model = problem.model
    column_of_joint = {int(j): c for c, j in enumerate(problem.joint_ids)}
    target_bodies, target_local = [], []
    for target in problem.targets:
        if target.kind == "site":
            body = int(model.site_bodyid[target.id])
            rot = _quat_to_mat(model.site_quat[target.id])
            local = model.site_pos[target.id] + rot @ target.local_offset
        else:
            body, local = target.id, target.local_offset
        target_bodies.append(body)
        target_local.append(local)

    needed: set[int] = set()
    for body in target_bodies:
        while body != 0:
            needed.add(body)
            body = int(model.body_parentid[body])
    order = sorted(needed)  # MuJoCo numbers every parent before its children
    slot_of = {b: s for s, b in enumerate(order)}

    bodies = []
    ancestor_cols: dict[int, set[int]] = {}
    for body in order:
        parent = int(model.body_parentid[body])
        cols = set(ancestor_cols.get(parent, set()))
        joints = []
        start, count = model.body_jntadr[body], model.body_jntnum[body]
        for jnt in range(start, start + count):
            jtype, padr = int(model.jnt_type[jnt]), int(model.jnt_qposadr[jnt])
            width = {_FREE: 7, _BALL: 4}.get(jtype, 1)
            column = column_of_joint.get(jnt, -1)
            if column >= 0:
                cols.add(column)
            axis = model.jnt_axis[jnt].copy()
            skew = _skew(axis)
            joints.append(
                _Joint(
                    type=jtype,
                    axis=axis,
                    pos=model.jnt_pos[jnt].copy(),
                    column=column,
                    value=problem.fixed_qpos[padr : padr + width].copy(),
                    qpos0=float(model.qpos0[padr]),
                    has_offset=bool(np.any(model.jnt_pos[jnt])),
                    skew=skew,
                    skew2=skew @ skew,
                )
            )
        ancestor_cols[body] = cols
        rot = _quat_to_mat(model.body_quat[body])
        bodies.append(
            _Body(
                parent_slot=slot_of.get(parent, -1),
                pos=model.body_pos[body].copy(),
                rot=rot,
                joints=tuple(joints),
            )
        )
    n_dof = problem.n_dof
    ancestor = np.zeros((problem.n_targets, n_dof), dtype=bool)
    for t, body in enumerate(target_bodies):
        ancestor[t, sorted(ancestor_cols[body])] = True
    hinge = model.jnt_type[problem.joint_ids] == _HINGE
    levels, fixed_values = _build_levels(bodies, problem.n_dof)
    return _Plan(
        bodies=tuple(bodies),
        levels=levels,
        fixed_values=fixed_values,
        target_slots=np.array([slot_of[b] for b in target_bodies]),
        target_local=np.array(target_local, dtype=float).reshape(-1, 3),
        hinge=hinge,
        ancestor=ancestor,
    )


def _build_levels(bodies: list[_Body], n_dof: int) -> tuple[tuple[_Level, ...], np.ndarray]:
    """Group the bodies by tree depth and their joints by (slot, kind) for batched passes."""
    depth: list[int] = []
    for body in bodies:
        depth.append(0 if body.parent_slot < 0 else depth[body.parent_slot] + 1)
    world = len(bodies)
    fixed_values: list[float] = []
    levels = []
    for d in range(max(depth) + 1):
        slots = [s for s, dd in enumerate(depth) if dd == d]
        members = [bodies[s] for s in slots]
        parents, pos, rot, joint_lists = [], [], [], []
        for body in members:
            joints = list(body.joints)
            if joints and joints[0].type == _FREE:  # a (fixed) free joint sets the pose outright
                value = joints[0].value
                parents.append(world)
                pos.append(value[:3])
                rot.append(_quat_to_mat(value[3:] / np.linalg.norm(value[3:])))
                joints = joints[1:]
            else:
                parents.append(world if body.parent_slot < 0 else body.parent_slot)
                pos.append(body.pos)
                rot.append(body.rot)
            joint_lists.append(joints)
        groups = []
        for slot in range(max(len(j) for j in joint_lists)):
            for kind in (_SLIDE, _HINGE, _BALL):
                picked = [
                    (i, j[slot])
                    for i, j in enumerate(joint_lists)
                    if len(j) > slot and j[slot].type == kind
                ]
                if not picked:
                    continue
                value_index = []
                for _, joint in picked:
                    if joint.column >= 0 or kind == _BALL:
                        value_index.append(max(joint.column, 0))
                    else:
                        value_index.append(n_dof + len(fixed_values))
                        fixed_values.append(float(joint.value[0]))
                groups.append(
                    _JointGroup(
                        kind=kind,
                        local=np.array([i for i, _ in picked]),
                        axis=np.array([j.axis for _, j in picked]),
                        pos=np.array([j.pos for _, j in picked]),
                        has_offset=any(j.has_offset for _, j in picked),
                        value_index=np.array(value_index),
                        qpos0=np.array([j.qpos0 for _, j in picked]),
                        columns=np.array([j.column for _, j in picked]),
                        skew=np.array([j.skew for _, j in picked]),
                        skew2=np.array([j.skew2 for _, j in picked]),
                        fixed_rot=np.array(
                            [
                                _quat_to_mat(j.value / np.linalg.norm(j.value))
                                if kind == _BALL
                                else np.eye(3)
                                for _, j in picked
                            ]
                        ),
                    )
                )
        rot_arr = np.array(rot)
        levels.append(
            _Level(
                slots=np.array(slots),
                parents=np.array(parents),
                pos=np.array(pos, dtype=float),
                rot=rot_arr,
                rot_is_identity=bool(np.allclose(rot_arr, np.eye(3), rtol=0, atol=0)),
                groups=tuple(groups),
            )
        )
    return tuple(levels), np.array(fixed_values)


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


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
    plan = _plan(problem)
    batch, n_dof = q.shape
    axes = np.zeros((batch, n_dof, 3))
    anchors = np.zeros((batch, n_dof, 3))
    n_slots = len(plan.bodies)
    frame_pos = np.zeros((batch, n_slots + 1, 3))  # the last slot is the world
    frame_rot = np.zeros((batch, n_slots + 1, 3, 3))
    frame_rot[:, n_slots] = np.eye(3)
    values = np.concatenate(
        [q, np.broadcast_to(plan.fixed_values, (batch, plan.fixed_values.size))], axis=1
    )
    for level in plan.levels:
        parent_rot = frame_rot[:, level.parents]  # (B, k, 3, 3)
        pos = frame_pos[:, level.parents] + _apply(parent_rot, level.pos)
        rot = parent_rot if level.rot_is_identity else _compose(parent_rot, level.rot)
        for group in level.groups:
            _apply_group(group, values, pos, rot, axes, anchors)
        frame_pos[:, level.slots] = pos
        frame_rot[:, level.slots] = rot
    points = frame_pos[:, plan.target_slots] + _apply(
        frame_rot[:, plan.target_slots], plan.target_local
    )
    return Kinematics(points=points, axes=axes, anchors=anchors)


def _apply(rot: np.ndarray, vec: np.ndarray) -> np.ndarray:
    """Rotate one constant vector per frame: (B, k, 3, 3) and (k, 3) -> (B, k, 3)."""
    # elementwise: NumPy's stacked matmul is slow for 3 x 3 blocks
    return (
        rot[..., 0] * vec[:, None, 0]
        + rot[..., 1] * vec[:, None, 1]
        + rot[..., 2] * vec[:, None, 2]
    )


def _compose(rot: np.ndarray, mat: np.ndarray) -> np.ndarray:
    """``rot @ mat`` per frame: (B, k, 3, 3) and constant (k, 3, 3) -> (B, k, 3, 3)."""
    return (
        rot[..., :, 0, None] * mat[:, None, 0, :]
        + rot[..., :, 1, None] * mat[:, None, 1, :]
        + rot[..., :, 2, None] * mat[:, None, 2, :]
    )


def _apply_group(group: _JointGroup, values, pos, rot, axes, anchors) -> None:
    """Compose one joint group onto its bodies' frames in place (as ``mj_kinematics``)."""
    r = rot[:, group.local]  # (B, g, 3, 3)
    p = pos[:, group.local]  # (B, g, 3)
    anchor = p + _apply(r, group.pos) if group.has_offset else p
    if group.kind != _BALL:
        axis_world = _apply(r, group.axis)  # (B, g, 3)
        optimised = group.columns >= 0
        axes[:, group.columns[optimised]] = axis_world[:, optimised]
        anchors[:, group.columns[optimised]] = anchor[:, optimised]
        value = values[:, group.value_index] - group.qpos0  # (B, g)
    if group.kind == _SLIDE:
        pos[:, group.local] = p + axis_world * value[..., None]
        return
    if group.kind == _HINGE:
        # R Rot(a, t) = cos R + sin [w]x R + (1 - cos) w a^T with w = R a (Rodrigues)
        sin, cos = np.sin(value)[..., None], np.cos(value)[..., None]  # (B, g, 1)
        wx, wy, wz = axis_world[..., 0, None], axis_world[..., 1, None], axis_world[..., 2, None]
        r0, r1, r2 = r[..., 0, :], r[..., 1, :], r[..., 2, :]
        cross = np.stack([wy * r2 - wz * r1, wz * r0 - wx * r2, wx * r1 - wy * r0], axis=-2)
        outer = axis_world[..., :, None] * group.axis[:, None, :]  # (B, g, 3, 3)
        r = cos[..., None] * (r - outer) + sin[..., None] * cross + outer
    else:
        r = _compose(r, group.fixed_rot)
    rot[:, group.local] = r
    if group.has_offset:
        pos[:, group.local] = anchor - _apply(r, group.pos)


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
    plan = _plan(problem)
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
