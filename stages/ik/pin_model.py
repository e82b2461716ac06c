"""A Pinocchio model of a MuJoCo kinematic tree, built from the compiled ``MjModel``.

The model is read from the compiled MuJoCo model (the one the stages simulate: default classes,
``compiler`` options, mounts and attachments already resolved), not re-parsed from the MJCF, so
the two describe the same tree to the last bit of every constant. MuJoCo's conventions map onto
Pinocchio's as follows:

- a body's frame is its parent's composed with ``(body_pos, body_quat)``, then its joints in
  order; a hinge rotates by ``q - qpos0`` about its axis through its anchor ``jnt_pos``, a slide
  translates by ``q - qpos0``. Each joint becomes a Pinocchio joint whose frame sits at the anchor
  with the body's orientation (``RevoluteUnaligned``/``PrismaticUnaligned`` about the same axis),
  so the Pinocchio coordinate is ``q - qpos0`` and its velocity/acceleration are MuJoCo's;
- a ball joint is ``Spherical`` (quaternion ``wxyz`` -> ``xyzw``), a free joint ``FreeFlyer``
  (position, then quaternion ``xyzw``), MuJoCo's quaternion used as it is (normalised). Their
  velocities are angular velocities in the body frame in both, but a free joint's *linear*
  velocity is MuJoCo's in the world frame and Pinocchio's in the body frame (velocity-level
  quantities of those rows differ by that rotation; IK keeps such joints fixed);
- a body without joints is welded to the joint it hangs from (its inertia is appended there);
- each body's mass, centre of mass ``body_ipos`` and principal inertia ``body_inertia`` about
  ``body_iquat`` become its ``pin.Inertia``; ``dof_armature`` becomes ``model.armature``.

Only the bodies below a *base* body are converted (a body id; the world, 0, by default). The
base's frame is the Pinocchio universe: for ``base = 0`` that is the MuJoCo world; otherwise the
model is a fixed-base tree in that body's frame (a hand's palm, with the wrist as its mount; the
base's own joints and mass are not part of it), and a caller gives gravity in that frame.
Tendons, equality constraints (coupled joints), contacts, joint limits, damping, springs,
frictionloss and gravity compensation are *not* part of the tree: :mod:`stages.sim.dynamics`
documents which of them its torque features include (Pinocchio 4.1's ``rnea`` and ``crba`` add
``model.armature``).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
import pinocchio as pin

__all__ = ["PinTree", "pin_tree"]

_HINGE = int(mujoco.mjtJoint.mjJNT_HINGE)
_SLIDE = int(mujoco.mjtJoint.mjJNT_SLIDE)
_BALL = int(mujoco.mjtJoint.mjJNT_BALL)
_FREE = int(mujoco.mjtJoint.mjJNT_FREE)


@dataclass(frozen=True, eq=False)
class PinTree:
    """A Pinocchio model of the bodies below a MuJoCo body and the maps between the two.

    Attributes:
        model: The Pinocchio model (universe: the base body's frame).
        mj_joints: MuJoCo joint id of each Pinocchio joint 1.., in Pinocchio order.  # (njoints-1,)
        body_joint: Pinocchio joint each converted MuJoCo body (and the base) moves with.
        body_in_joint: Pose of each such MuJoCo body's frame in its joint's frame.
        qpos_rows: MuJoCo qpos address of each Pinocchio q row.  # (nq,)
        dof_rows: MuJoCo dof address of each Pinocchio v row (== MuJoCo order).  # (nv,)
    """

    model: pin.Model
    mj_joints: np.ndarray
    body_joint: dict[int, int]
    body_in_joint: dict[int, pin.SE3]
    qpos_rows: np.ndarray
    dof_rows: np.ndarray
    _qpos0: np.ndarray  # MuJoCo qpos0 of each hinge/slide q row (0 elsewhere)
    _quat_rows: tuple[tuple[int, int], ...]  # (pin q row, MuJoCo qpos row) of each quaternion

    def q_of(self, qpos: np.ndarray) -> np.ndarray:
        """Pinocchio configurations of MuJoCo ``qpos`` rows (full model qpos).

        Args:
            qpos: MuJoCo configurations.  # (nq_mj,) or (B, nq_mj)

        Returns:
            Pinocchio configurations.  # (nq,) or (B, nq)
        """
        qpos = np.asarray(qpos, dtype=float)
        q = qpos[..., self.qpos_rows] - self._qpos0
        for row, src in self._quat_rows:  # wxyz -> xyzw, normalised as mj_kinematics does
            quat = qpos[..., [src + 1, src + 2, src + 3, src]]
            q[..., row : row + 4] = quat / np.linalg.norm(quat, axis=-1, keepdims=True)
        return q

    def frame_pose(self, body: int, pos: np.ndarray, quat: np.ndarray | None = None) -> pin.SE3:
        """A frame fixed to a MuJoCo body (``pos``, ``quat`` in the body frame) in its joint's
        frame."""
        rot = np.eye(3) if quat is None else _quat_mat(quat)
        return self.body_in_joint[body] * pin.SE3(rot, np.asarray(pos, dtype=float))

    def site_pose(self, mj: mujoco.MjModel, site: int) -> tuple[int, pin.SE3]:
        """Pinocchio joint and placement of a MuJoCo site on a converted body (or the base)."""
        body = int(mj.site_bodyid[site])
        return self.body_joint[body], self.frame_pose(body, mj.site_pos[site], mj.site_quat[site])


def _quat_mat(quat: np.ndarray) -> np.ndarray:
    mat = np.empty(9)
    mujoco.mju_quat2Mat(mat, np.asarray(quat, dtype=float))
    return mat.reshape(3, 3)


def _inertia(mj: mujoco.MjModel, body: int, scale: float) -> pin.Inertia:
    """The body's inertia in its own frame, mass and rotational inertia times ``scale``."""
    rot = _quat_mat(mj.body_iquat[body])
    inertia = rot @ np.diag(mj.body_inertia[body]) @ rot.T
    return pin.Inertia(
        scale * float(mj.body_mass[body]), mj.body_ipos[body].copy(), scale * inertia
    )


def _joint_model(mj: mujoco.MjModel, jnt: int):
    jtype = int(mj.jnt_type[jnt])
    if jtype == _HINGE:
        return pin.JointModelRevoluteUnaligned(mj.jnt_axis[jnt].copy())
    if jtype == _SLIDE:
        return pin.JointModelPrismaticUnaligned(mj.jnt_axis[jnt].copy())
    return pin.JointModelSpherical() if jtype == _BALL else pin.JointModelFreeFlyer()


def pin_tree(mj: mujoco.MjModel, base: int = 0, mass_scale: np.ndarray | None = None) -> PinTree:
    """Convert the bodies below MuJoCo body ``base`` (the whole model for the world, 0).

    Args:
        mj: The compiled MuJoCo model.
        base: Body id of the fixed base: its frame is the Pinocchio universe, its descendants
            (not the base itself, nor its own joints) are converted.
        mass_scale: Per-body factor on mass and inertia (e.g. ``body_gravcomp``: a model whose
            gravity torque is MuJoCo's gravity compensation); default 1.  # (nbody,)

    Returns:
        The Pinocchio model and its maps (see :class:`PinTree`).
    """
    if not 0 <= base < mj.nbody:
        raise ValueError(f"base body {base} out of range; valid: 0..{mj.nbody - 1}")
    model = pin.Model()
    body_joint: dict[int, int] = {base: 0}
    body_in_joint: dict[int, pin.SE3] = {base: pin.SE3.Identity()}
    mj_joints, qpos_rows, dof_rows, qpos0, quat_rows = [], [], [], [], []
    scale = np.ones(mj.nbody) if mass_scale is None else np.asarray(mass_scale, dtype=float)
    for body in range(base + 1, mj.nbody):  # MuJoCo numbers every parent before its children
        parent = int(mj.body_parentid[body])
        if parent not in body_joint:
            continue  # not below the base
        parent_joint, parent_pose = body_joint[parent], body_in_joint[parent]
        pose = parent_pose * pin.SE3(_quat_mat(mj.body_quat[body]), mj.body_pos[body].copy())
        joint, anchor = parent_joint, None
        start, count = int(mj.body_jntadr[body]), int(mj.body_jntnum[body])
        for jnt in range(start, start + count):
            offset = mj.jnt_pos[jnt].copy()
            if int(mj.jnt_type[jnt]) == _FREE:
                if parent != 0:
                    raise ValueError("a free joint is supported only on a child of the world")
                placement = pin.SE3.Identity()  # MuJoCo's free qpos is the world pose
            elif anchor is None:
                placement = pose * pin.SE3(np.eye(3), offset)
            else:
                placement = pin.SE3(np.eye(3), offset - anchor)
            name = mujoco.mj_id2name(mj, mujoco.mjtObj.mjOBJ_JOINT, jnt) or f"joint{jnt}"
            jm = _joint_model(mj, jnt)
            joint = model.addJoint(joint, jm, placement, name)
            anchor = offset if int(mj.jnt_type[jnt]) != _FREE else np.zeros(3)
            mj_joints.append(jnt)
            adr, dof = int(mj.jnt_qposadr[jnt]), int(mj.jnt_dofadr[jnt])
            nq, nv = jm.nq, jm.nv
            qpos_rows.extend(range(adr, adr + nq))
            dof_rows.extend(range(dof, dof + nv))
            if nq == 1:
                qpos0.append(float(mj.qpos0[adr]))
            else:
                qpos0.extend([0.0] * nq)
                # pin orders (x, y, z, w); MuJoCo's quaternion starts at adr (+3 for a free joint)
                quat_rows.append((len(qpos_rows) - 4, adr + (3 if nq == 7 else 0)))
        if count:
            pose = pin.SE3(np.eye(3), -anchor)
        body_joint[body], body_in_joint[body] = joint, pose
        model.appendBodyToJoint(joint, _inertia(mj, body, float(scale[body])), pose)
    model.armature[:] = mj.dof_armature[dof_rows] if dof_rows else model.armature
    return PinTree(
        model=model,
        mj_joints=np.array(mj_joints, dtype=int),
        body_joint=body_joint,
        body_in_joint=body_in_joint,
        qpos_rows=np.array(qpos_rows, dtype=int),
        dof_rows=np.array(dof_rows, dtype=int),
        _qpos0=np.array(qpos0, dtype=float),
        _quat_rows=tuple(quat_rows),
    )
