"""The kinematic plan of an IK problem: the bodies and joints its forward pass visits.

Built once per :class:`~stages.ik.problem.IKProblem` (cached) from the MuJoCo model: only the
bodies on the paths from the world to the tip points, grouped by tree depth (a level: every
finger's link of one depth at once) and, within a level, their joints by (slot, kind) into
groups that :mod:`stages.ik.kinematics` composes in one vectorised step each. Joints that are not
optimised get their values from ``problem.fixed_qpos``.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass, field

import mujoco
import numpy as np

from stages.ik.problem import IKProblem

__all__ = ["BALL", "HINGE", "SLIDE", "JointGroup", "Level", "Plan", "Terms", "plan_of", "terms_of"]

HINGE = int(mujoco.mjtJoint.mjJNT_HINGE)
SLIDE = int(mujoco.mjtJoint.mjJNT_SLIDE)
BALL = int(mujoco.mjtJoint.mjJNT_BALL)
_FREE = int(mujoco.mjtJoint.mjJNT_FREE)


Terms = tuple[tuple[int, "np.ndarray | None"], ...]
"""The nonzero columns ``j`` of constant vectors ``v`` (k, 3), each with its coefficients
``v[:, j]`` shaped (k, 1, 1) for batch-last broadcasting, or None where every one is 1."""


def terms_of(vectors: np.ndarray) -> Terms:
    """The :data:`Terms` of constant vectors (k, 3): a product ``R v`` then sums only the
    columns of ``R`` that can contribute (dropping ``0 * x`` terms keeps every value)."""
    vectors = np.asarray(vectors, dtype=float).reshape(-1, 3)
    terms = []
    for j in range(3):
        column = vectors[:, j]
        if np.any(column != 0.0):
            terms.append((j, None if np.all(column == 1.0) else column[:, None, None].copy()))
    return tuple(terms)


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
class JointGroup:
    """Joints that act at once: the same joint slot of bodies at one tree depth, one kind."""

    kind: int  # HINGE, SLIDE or BALL (fixed)
    local: np.ndarray  # (g,) index of each joint's body within its level
    axis: np.ndarray  # (g, 3)
    pos: np.ndarray  # (g, 3) anchor in the body frame [m]
    has_offset: bool
    columns: np.ndarray  # (g,) column in q of optimised joints, -1 for fixed ones
    all_optimised: bool  # every joint of the group is optimised
    whole: bool  # the group holds every body of its level, in order
    start: int  # first row of the group's joints in the pass's joint-value arrays
    fixed_rot: np.ndarray  # (g, 3, 3) rotation of a fixed ball joint
    axis_terms: Terms  # of ``axis``
    pos_terms: Terms  # of ``pos``


@dataclass(frozen=True)
class Level:
    slots: np.ndarray  # (k,) plan slots of the bodies at this depth
    parents: np.ndarray  # (k,) plan slots of their parents (the world is the last slot)
    pos: np.ndarray  # (k, 3) body_pos [m]
    rot: np.ndarray  # (k, 3, 3) body_quat as a matrix
    rot_is_identity: bool
    groups: tuple[JointGroup, ...]
    pos_terms: Terms  # of ``pos``
    frames: slice | np.ndarray  # where the pass keeps these bodies' frames (level-major order)
    parent_frames: slice | np.ndarray  # and where their parents' frames are


@dataclass(frozen=True)
class Plan:
    bodies: tuple[_Body, ...]
    levels: tuple[Level, ...]
    fixed_values: np.ndarray  # (n_fixed,) values of the fixed hinge/slide joints
    joint_values: np.ndarray  # (J,) column of q_ext of every hinge/slide joint, group order
    joint_qpos0: np.ndarray  # (J,) their qpos0
    rodrigues: np.ndarray  # (J, 3, 3, 3) I, [a]x, [a]x^2 of each (zero for slides)
    target_slots: np.ndarray  # (n_targets,) plan slot of each target's body
    target_local: np.ndarray  # (n_targets, 3) point in its body frame [m]
    target_terms: Terms  # of ``target_local``
    target_frames: np.ndarray  # (n_targets,) frame of each target's body in the pass
    dof_rows: np.ndarray  # (n_dof,) row of each optimised dof in the joint-value arrays, J if none
    hinge: np.ndarray  # (n_dof,) bool
    ancestor: np.ndarray  # (n_targets, n_dof) bool: dof moves the target


_PLANS: weakref.WeakKeyDictionary[IKProblem, Plan] = weakref.WeakKeyDictionary()


def _quat_to_mat(quat: np.ndarray) -> np.ndarray:
    mat = np.empty(9)
    mujoco.mju_quat2Mat(mat, np.asarray(quat, dtype=float))
    return mat.reshape(3, 3)


def plan_of(problem: IKProblem) -> Plan:
    plan = _PLANS.get(problem)
    if plan is None:
        plan = _build_plan(problem)
        _PLANS[problem] = plan
    return plan


def _build_plan(problem: IKProblem) -> Plan:
    model = problem.model
    target_bodies, target_local = _target_points(problem)
    needed: set[int] = set()
    for body in target_bodies:
        while body != 0:
            needed.add(body)
            body = int(model.body_parentid[body])
    order = sorted(needed)  # MuJoCo numbers every parent before its children
    slot_of = {b: s for s, b in enumerate(order)}
    bodies, ancestor_cols = _plan_bodies(problem, order, slot_of)
    n_dof = problem.n_dof
    ancestor = np.zeros((problem.n_targets, n_dof), dtype=bool)
    for t, body in enumerate(target_bodies):
        ancestor[t, sorted(ancestor_cols[body])] = True
    hinge = model.jnt_type[problem.joint_ids] == HINGE
    levels, fixed_values, (values, qpos0, rodrigues), frame_of = _build_levels(bodies, n_dof)
    dof_rows = np.full(n_dof, len(values))  # a dof that moves no target: the zero row
    for level in levels:
        for group in level.groups:
            for i, column in enumerate(group.columns):
                if group.kind != BALL and column >= 0:
                    dof_rows[column] = group.start + i
    return Plan(
        joint_values=values,
        joint_qpos0=qpos0,
        rodrigues=rodrigues,
        bodies=tuple(bodies),
        levels=levels,
        fixed_values=fixed_values,
        target_slots=np.array([slot_of[b] for b in target_bodies]),
        target_local=np.array(target_local, dtype=float).reshape(-1, 3),
        target_terms=terms_of(np.array(target_local, dtype=float)),
        target_frames=np.array([frame_of[slot_of[b]] for b in target_bodies]),
        dof_rows=dof_rows,
        hinge=hinge,
        ancestor=ancestor,
    )


def _target_points(problem: IKProblem) -> tuple[list[int], list[np.ndarray]]:
    """Each target's body and its point in that body's frame [m]."""
    model = problem.model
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
    return target_bodies, target_local


def _plan_bodies(
    problem: IKProblem, order: list[int], slot_of: dict[int, int]
) -> tuple[list[_Body], dict[int, set[int]]]:
    """The plan's bodies (``order``, parents first) and, per body, the q_ext columns of the
    optimised joints that move it."""
    model = problem.model
    column_of_joint = {int(j): c for c, j in enumerate(problem.joint_ids)}
    bodies = []
    ancestor_cols: dict[int, set[int]] = {}
    for body in order:
        parent = int(model.body_parentid[body])
        cols = set(ancestor_cols.get(parent, set()))
        joints = []
        start, count = model.body_jntadr[body], model.body_jntnum[body]
        for jnt in range(start, start + count):
            column = column_of_joint.get(jnt, -1)
            if column >= 0:
                cols.add(column)
            joints.append(_joint(problem, jnt, column))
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
    return bodies, ancestor_cols


def _joint(problem: IKProblem, jnt: int, column: int) -> _Joint:
    model = problem.model
    jtype, padr = int(model.jnt_type[jnt]), int(model.jnt_qposadr[jnt])
    width = {_FREE: 7, BALL: 4}.get(jtype, 1)
    axis = model.jnt_axis[jnt].copy()
    skew = _skew(axis)
    return _Joint(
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


@dataclass
class _JointValues:
    """The joint-value arrays _build_levels fills, group by group."""

    n_dof: int
    fixed_values: list[float] = field(default_factory=list)
    joint_values: list[int] = field(default_factory=list)  # q_ext column of each hinge/slide
    joint_qpos0: list[float] = field(default_factory=list)
    rodrigues: list[np.ndarray] = field(default_factory=list)


def _build_levels(bodies: list[_Body], n_dof: int):
    """Group the bodies by tree depth and their joints by (slot, kind) for batched passes."""
    depth: list[int] = []
    for body in bodies:
        depth.append(0 if body.parent_slot < 0 else depth[body.parent_slot] + 1)
    world = len(bodies)
    acc = _JointValues(n_dof)
    levels = []
    frame_of = {world: world}  # plan slot -> frame in the pass, numbered level by level
    for d in range(max(depth) + 1):
        slots = [s for s, dd in enumerate(depth) if dd == d]
        frame_of.update((s, len(frame_of) - 1) for s in slots)
        members = [bodies[s] for s in slots]
        parents, pos, rot, joint_lists = _level_frames(members, world)
        groups = []
        for slot in range(max(len(j) for j in joint_lists)):
            for kind in (SLIDE, HINGE, BALL):
                picked = [
                    (i, j[slot])
                    for i, j in enumerate(joint_lists)
                    if len(j) > slot and j[slot].type == kind
                ]
                if picked:
                    groups.append(_joint_group(kind, picked, len(members), acc))
        rot_arr = np.array(rot)
        levels.append(
            Level(
                slots=np.array(slots),
                parents=np.array(parents),
                pos=np.array(pos, dtype=float),
                rot=rot_arr,
                rot_is_identity=bool(np.allclose(rot_arr, np.eye(3), rtol=0, atol=0)),
                groups=tuple(groups),
                pos_terms=terms_of(np.array(pos, dtype=float)),
                frames=_index([frame_of[s] for s in slots]),
                parent_frames=_index([frame_of[s] for s in parents]),
            )
        )
    joints = (
        np.array(acc.joint_values, dtype=int),
        np.array(acc.joint_qpos0, dtype=float),
        np.array(acc.rodrigues, dtype=float).reshape(-1, 3, 3, 3),
    )
    return tuple(levels), np.array(acc.fixed_values), joints, frame_of


def _level_frames(members: list[_Body], world: int):
    """Parent slot, body position and rotation of each member of a level, and its joints
    (a fixed free joint sets the body pose outright and is dropped)."""
    parents, pos, rot, joint_lists = [], [], [], []
    for body in members:
        joints = list(body.joints)
        if joints and joints[0].type == _FREE:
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
    return parents, pos, rot, joint_lists


def _joint_group(
    kind: int, picked: list[tuple[int, _Joint]], n_members: int, acc: _JointValues
) -> JointGroup:
    """The group of ``picked`` (level-local index, joint) pairs of one kind; appends their
    values to ``acc``."""
    value_index = []
    for _, joint in picked:
        if joint.column >= 0 or kind == BALL:
            value_index.append(max(joint.column, 0))
        else:
            value_index.append(acc.n_dof + len(acc.fixed_values))
            acc.fixed_values.append(float(joint.value[0]))
    start = len(acc.joint_values)
    if kind != BALL:
        acc.joint_values.extend(value_index)
        acc.joint_qpos0.extend(j.qpos0 for _, j in picked)
        acc.rodrigues.extend(
            np.stack([np.eye(3), j.skew, j.skew2]) * (kind == HINGE) for _, j in picked
        )
    axis = np.array([j.axis for _, j in picked])
    pos_j = np.array([j.pos for _, j in picked])
    return JointGroup(
        kind=kind,
        local=np.array([i for i, _ in picked]),
        axis=axis,
        pos=pos_j,
        axis_terms=terms_of(axis),
        pos_terms=terms_of(pos_j),
        has_offset=any(j.has_offset for _, j in picked),
        columns=np.array([j.column for _, j in picked]),
        all_optimised=all(j.column >= 0 for _, j in picked),
        whole=[i for i, _ in picked] == list(range(n_members)),
        start=start,
        fixed_rot=np.array(
            [
                _quat_to_mat(j.value / np.linalg.norm(j.value)) if kind == BALL else np.eye(3)
                for _, j in picked
            ]
        ),
    )


def _index(rows: list[int]) -> slice | np.ndarray:
    """``rows`` as a slice where they are consecutive (a view instead of a gather), else as
    an index array."""
    if rows == list(range(rows[0], rows[0] + len(rows))):
        return slice(rows[0], rows[0] + len(rows))
    return np.array(rows)


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
