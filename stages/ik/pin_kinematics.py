"""Forward kinematics and point Jacobians of an IK problem with Pinocchio (batch by loop).

The same interface as :mod:`stages.ik.kinematics` (the NumPy kinematics the batched solver
uses): :func:`forward_kinematics` returns the same :class:`~stages.ik.kinematics.Kinematics`
(tip points, world axes and anchors of the optimised joints), so
:func:`~stages.ik.kinematics.jacobians_from` builds Jacobians from it unchanged;
:func:`points_and_jacobians` (and :func:`point_jacobians`) take points and Jacobians from one
``computeJointJacobians`` call per configuration (the world-frame joint twists ``data.J``), and
:func:`frame_jacobians` from Pinocchio's frame API (``getFrameJacobian``, ``LOCAL_WORLD_ALIGNED``).
The model is :func:`stages.ik.pin_model.pin_tree` of the problem's MuJoCo model with one
operational frame per tip point, built once per problem (cached). Pinocchio evaluates one
configuration per call, so a batch is a Python loop over rows; ``benchmarks/ik_pinocchio.py``
measures what that costs against the vectorised NumPy pass.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass
from typing import NamedTuple

import mujoco
import numpy as np
import pinocchio as pin

from stages.ik.kinematics import Kinematics
from stages.ik.pin_model import PinTree, pin_tree
from stages.ik.problem import IKProblem, IKProblemError

__all__ = [
    "PinKinematics",
    "PinPass",
    "forward_kinematics",
    "forward_points",
    "frame_jacobians",
    "pin_kinematics",
    "point_jacobians",
    "points_and_jacobians",
]


@dataclass(frozen=True, eq=False)
class PinKinematics:
    """The Pinocchio side of one :class:`IKProblem`.

    Attributes:
        tree: The converted model.
        data: Its work data (not thread-safe: one per process, as the problem cache).
        frames: Pinocchio frame id of each tip point.  # (n_targets,)
        joints: Pinocchio joint id of each optimised dof.  # (n_dof,)
        axes: Each optimised dof's axis in its joint frame.  # (n_dof, 3)
        columns: Pinocchio velocity row of each optimised dof.  # (n_dof,)
        q_rows: Pinocchio configuration row of each optimised dof.  # (n_dof,)
        hinge: Whether each optimised dof is a hinge (else a slide).  # (n_dof,)
        tip_joints: The distinct joints the tip points hang from.
        tip_of_target: Index into ``tip_joints`` of each tip point.  # (n_targets,)
        tip_local: Each tip point in its joint's frame [m].  # (n_targets, 3)
        ancestor: Whether a dof moves a tip point.  # (n_targets, n_dof)
    """

    tree: PinTree
    data: pin.Data
    frames: tuple[int, ...]
    joints: tuple[int, ...]
    axes: np.ndarray
    columns: np.ndarray
    q_rows: np.ndarray
    hinge: np.ndarray
    tip_joints: tuple[int, ...]
    tip_of_target: np.ndarray
    tip_local: np.ndarray
    ancestor: np.ndarray


_CACHE: weakref.WeakKeyDictionary[IKProblem, PinKinematics] = weakref.WeakKeyDictionary()


def pin_kinematics(problem: IKProblem) -> PinKinematics:
    """The (cached) Pinocchio model of a problem, its tip frames and dof maps."""
    found = _CACHE.get(problem)
    if found is not None:
        return found
    mj = problem.model
    tree = pin_tree(mj)
    model = tree.model
    frames, tip_joint, tip_local = [], [], []
    for k, target in enumerate(problem.targets):
        if target.kind == "site":
            joint, pose = tree.site_pose(mj, target.id)
            pose = pose * pin.SE3(np.eye(3), target.local_offset.copy())
        else:
            joint = tree.body_joint[target.id]
            pose = tree.frame_pose(target.id, target.local_offset)
        frame = pin.Frame(f"tip{k}", joint, pose, pin.FrameType.OP_FRAME)
        frames.append(model.addFrame(frame, False))
        tip_joint.append(joint)
        tip_local.append(pose.translation.copy())
    row_of_dof = {int(d): r for r, d in enumerate(tree.dof_rows)}
    joint_of_mj = {int(j): i + 1 for i, j in enumerate(tree.mj_joints)}
    joints = tuple(joint_of_mj[int(j)] for j in problem.joint_ids)
    axes = np.array([model.joints[j].extract().axis for j in joints], dtype=float)
    tip_joints = tuple(sorted(set(tip_joint)))
    ancestor = np.array([[j in model.supports[t] for j in joints] for t in tip_joint], dtype=bool)
    found = PinKinematics(
        tree=tree,
        data=model.createData(),
        frames=tuple(frames),
        joints=joints,
        axes=axes.reshape(-1, 3),
        columns=np.array([row_of_dof[int(d)] for d in problem.dof_indices], dtype=int),
        q_rows=np.array([model.joints[j].idx_q for j in joints], dtype=int),
        hinge=problem.model.jnt_type[problem.joint_ids] == mujoco.mjtJoint.mjJNT_HINGE,
        tip_joints=tip_joints,
        tip_of_target=np.array([tip_joints.index(j) for j in tip_joint], dtype=int),
        tip_local=np.array(tip_local, dtype=float).reshape(-1, 3),
        ancestor=ancestor.reshape(problem.n_targets, problem.n_dof),
    )
    _CACHE[problem] = found
    return found


def _configurations(problem: IKProblem, q: np.ndarray) -> tuple[PinKinematics, np.ndarray]:
    q = np.asarray(q, dtype=float)
    if q.ndim != 2 or q.shape[1] != problem.n_dof:
        raise IKProblemError(f"q must have shape (B, {problem.n_dof}), got {q.shape}")
    kin = pin_kinematics(problem)
    return kin, kin.tree.q_of(problem.full_qpos(q))


def forward_kinematics(problem: IKProblem, q: np.ndarray) -> Kinematics:
    """Tip points and optimised-joint axes/anchors for a batch of configurations.

    Args:
        problem: The IK problem.
        q: Optimised joint values, dof order [m | rad].  # (B, n_dof)

    Returns:
        World points, joint axes and joint anchors, as
        :func:`stages.ik.kinematics.forward_kinematics` (a slide's anchor is where it is before
        it moves, as MuJoCo's ``xanchor``); a dof that moves no tip point gets its real axis
        and anchor here, zeros there (neither enters a Jacobian).
    """
    kin, qs = _configurations(problem, q)
    model, data = kin.tree.model, kin.data
    batch = len(qs)
    points = np.empty((batch, problem.n_targets, 3))
    rot = np.empty((batch, problem.n_dof, 3, 3))
    anchors = np.empty((batch, problem.n_dof, 3))
    for b in range(batch):
        pin.forwardKinematics(model, data, qs[b])
        placements = data.oMi.tolist()
        for t, frame in enumerate(kin.frames):
            points[b, t] = pin.updateFramePlacement(model, data, frame).translation
        for d, joint in enumerate(kin.joints):
            rot[b, d] = placements[joint].rotation
            anchors[b, d] = placements[joint].translation
    axes = np.einsum("bdij,dj->bdi", rot, kin.axes)
    slide = ~kin.hinge
    if slide.any():  # back to the anchor before the slide's own translation
        anchors[:, slide] -= axes[:, slide] * qs[:, kin.q_rows[slide], None]
    return Kinematics(points=points, axes=axes, anchors=anchors)


class PinPass(NamedTuple):
    """Tip points and their Jacobians from one Pinocchio pass per configuration.

    Attributes:
        points: World positions of the tip points [m].  # (B, n_targets, 3)
        jac: d(point)/d(q) [m/rad | 1].  # (B, n_targets, 3, n_dof)
    """

    points: np.ndarray
    jac: np.ndarray


def points_and_jacobians(problem: IKProblem, q: np.ndarray) -> PinPass:
    """Tip points and position Jacobians, both from ``computeJointJacobians``.

    Per configuration one Pinocchio call fills every joint placement and the world-frame
    joint Jacobian ``data.J`` (twists ``(v, w)`` at the world origin); a point ``p`` moved by a
    dof then has the column ``v + w x p`` (zero where the dof is not its ancestor). Only the
    placements of the tip points' joints are read back into Python.

    Args:
        problem: The IK problem.
        q: Optimised joint values, dof order [m | rad].  # (B, n_dof)
    """
    kin, qs = _configurations(problem, q)
    model, data = kin.tree.model, kin.data
    batch = len(qs)
    homogeneous = np.empty((batch, len(kin.tip_joints), 4, 4))
    twists = np.empty((batch, 6, model.nv))
    for b in range(batch):
        pin.computeJointJacobians(model, data, qs[b])
        placements = data.oMi.tolist()
        for k, joint in enumerate(kin.tip_joints):
            homogeneous[b, k] = placements[joint].homogeneous
        twists[b] = data.J
    pose = homogeneous[:, kin.tip_of_target]  # (B, n_targets, 4, 4)
    points = np.einsum("btij,tj->bti", pose[:, :, :3, :3], kin.tip_local) + pose[:, :, :3, 3]
    twist = twists[:, :, kin.columns]  # (B, 6, n_dof)
    lin, ang = twist[:, None, :3], twist[:, None, 3:]  # (B, 1, 3, n_dof)
    p = points[..., None]  # (B, n_targets, 3, 1)
    jac = lin + np.cross(ang, p, axis=2)
    jac *= kin.ancestor[None, :, None, :]
    return PinPass(points=points, jac=jac)


def forward_points(problem: IKProblem, q: np.ndarray) -> np.ndarray:
    """World positions of the tip points [m].  # (B, n_targets, 3)"""
    return points_and_jacobians(problem, q).points


def point_jacobians(problem: IKProblem, q: np.ndarray) -> np.ndarray:
    """Position Jacobians of the tip points (:func:`points_and_jacobians`).

    Returns:
        d(point)/d(q) [m/rad | 1].  # (B, n_targets, 3, n_dof)
    """
    return points_and_jacobians(problem, q).jac


def frame_jacobians(problem: IKProblem, q: np.ndarray) -> np.ndarray:
    """The same Jacobians from Pinocchio's frame API (``getFrameJacobian`` in the
    ``LOCAL_WORLD_ALIGNED`` frame, position rows), one call per tip: the reference the fast
    path is tested against.  # (B, n_targets, 3, n_dof)"""
    kin, qs = _configurations(problem, q)
    model, data = kin.tree.model, kin.data
    world = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    jac = np.empty((len(qs), problem.n_targets, 3, problem.n_dof))
    for b in range(len(qs)):
        pin.computeJointJacobians(model, data, qs[b])
        for t, frame in enumerate(kin.frames):
            jac[b, t] = pin.getFrameJacobian(model, data, frame, world)[:3, kin.columns]
    return jac
