"""Joint-torque features of a hand from its inverse dynamics (Pinocchio ``rnea``).

DexCompose's Task-A stabilizer observes *torque features for the preserved joints* (issue 27):
what the fingers' joints must exert for the motion they make, so that the difference to the
torque the actuators really apply tells the policy how hard the object pushes back. This module
computes them with Pinocchio on the tree of the compiled MuJoCo model
(:func:`stages.ik.pin_model.pin_tree`), one configuration per ``pin.rnea`` call.

Which part of the hand (``base``): the bodies below one body. With the world every wrist and
finger joint is a dof and gravity is the world's; with the palm only the finger joints are dofs
and the model is a fixed-base tree in the palm's frame (the wrist is its mount, the palm's own
joints are not dofs): a caller gives the palm's orientation (and, optionally, its linear
acceleration) per configuration, and gravity is turned into that frame. A mount that *rotates*
is not modelled that way (its angular velocity and acceleration act on the fingers too); the
world-based model covers it.

The features (:class:`TorqueFeatures`, per dof of the subtree, MuJoCo dof order) and what they
include, in MuJoCo's terms:

- ``gravity``: ``g(q)`` (``pin.computeGeneralizedGravity``), the torque that holds the joints
  against gravity (the mount's acceleration not included); MuJoCo's ``qfrc_bias`` at zero
  velocity.
- ``inverse``: ``M(q) qdd + C(q, qd) qd + g(q)`` with the rotor inertia (gravity minus the
  mount's linear acceleration, for a palm-based model given one): ``pin.rnea`` of the tree
  plus ``dof_armature * qdd`` (MuJoCo adds the armature to ``M``'s diagonal).
- ``passive``: the joint-space passive forces MuJoCo applies at ``(q, qd)``: joint damping
  ``-dof_damping qd``, joint springs ``-jnt_stiffness (q - qpos_spring)`` and gravity compensation
  (``body_gravcomp``: the gravity torque, of gravity alone, of the compensated part of each
  body's mass, minus joints whose ``jnt_actgravcomp`` routes it through the actuators); the model's
  ``mjDSBL_DAMPER``/``mjDSBL_SPRING``/``mjDSBL_GRAVITY`` flags are honoured, as MuJoCo does.
- ``actuation``: ``inverse - passive``, the torque the actuators must supply for this motion in
  free space: MuJoCo's ``qfrc_inverse`` with constraints disabled. The stabilizer's contact
  signal is the applied torque minus this (``qfrc_actuator - actuation``: what contacts, joint
  limits and frictionloss take up).

Not included (each is a constraint or a tendon in MuJoCo, not a term of the tree): contacts,
joint limits, ``frictionloss``, equality constraints, tendon springs/damping/actuation. A
coupled pair (the Menagerie Shadow hand's J1/J2, driven through one fixed tendon) has one
feature per joint; the tendon's actuator supplies the same torque to both.
"""

from __future__ import annotations

from typing import NamedTuple

import mujoco
import numpy as np
import pinocchio as pin

from stages.ik.pin_model import PinTree, pin_tree

__all__ = ["HandDynamics", "TorqueFeatures"]

_HINGE_SLIDE = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))


class TorqueFeatures(NamedTuple):
    """Per-dof torques [N m | N] of a batch of states (MuJoCo dof order).  # each (B, nv)"""

    gravity: np.ndarray
    inverse: np.ndarray
    passive: np.ndarray
    actuation: np.ndarray


class HandDynamics:
    """Inverse dynamics of the bodies below one body of a MuJoCo model.

    Args:
        model: The compiled MuJoCo model (e.g. a hand-only :func:`stages.sim.scene.build_scene`).
        base: The fixed base (a body name or id; e.g. the palm); the world (0) by default.

    Attributes:
        dofs: MuJoCo dof address of each feature column.  # (nv,)
        joint_names: The dofs' joint names.
    """

    def __init__(self, model: mujoco.MjModel, base: str | int = 0):
        if isinstance(base, str):
            body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, base)
            if body < 0:
                names = [model.body(b).name for b in range(model.nbody)]
                raise ValueError(f"no body {base!r} in the model; valid: {names}")
            base = body
        self.mj = model
        self.base = int(base)
        self.tree: PinTree = pin_tree(model, self.base)
        # the rotor inertia is added here, not left to rnea (whether pin.rnea adds
        # model.armature depends on the Pinocchio version; 4.1 does)
        self._armature = self.tree.model.armature.copy()
        self.tree.model.armature[:] = 0.0
        if any(int(model.jnt_type[j]) not in _HINGE_SLIDE for j in self.tree.mj_joints):
            raise ValueError("HandDynamics supports hinge and slide joints only")
        self._data = self.tree.model.createData()
        self._gravcomp: PinTree | None = None  # the compensated masses (gravity off: no torque)
        if np.any(model.body_gravcomp):
            self._gravcomp = pin_tree(model, self.base, mass_scale=model.body_gravcomp)
            self._gravcomp_data = self._gravcomp.model.createData()
        joints = self.tree.mj_joints
        self.dofs = self.tree.dof_rows
        self.joint_names = tuple(model.joint(int(j)).name for j in joints)
        off = model.opt.disableflags
        damper = not off & mujoco.mjtDisableBit.mjDSBL_DAMPER
        spring = not off & mujoco.mjtDisableBit.mjDSBL_SPRING
        self._damping = model.dof_damping[self.dofs] * damper
        self._stiffness = model.jnt_stiffness[joints] * spring
        self._spring = model.qpos_spring[model.jnt_qposadr[joints]].copy()
        self._passive_gravcomp = ~model.jnt_actgravcomp[joints].astype(bool)
        self._qpos_rows = model.jnt_qposadr[joints]

    @property
    def nv(self) -> int:
        """Number of dofs below the base."""
        return int(self.tree.model.nv)

    def _gravity_local(self, batch: int, mount_rot, mount_acc) -> np.ndarray:
        """Gravity (minus the mount's linear acceleration) in the universe frame.  # (B, 3)"""
        g = np.broadcast_to(self.mj.opt.gravity, (batch, 3)).astype(float)
        if self.mj.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_GRAVITY:
            g = np.zeros((batch, 3))
        if mount_acc is not None:
            g = g - np.broadcast_to(np.asarray(mount_acc, dtype=float), (batch, 3))
        if mount_rot is None:
            if self.base != 0:
                raise ValueError("a base other than the world needs mount_rot (its orientation)")
            return g
        rot = np.broadcast_to(np.asarray(mount_rot, dtype=float), (batch, 3, 3))
        return np.einsum("bji,bj->bi", rot, g)  # R^T g

    def features(
        self,
        q: np.ndarray,
        qd: np.ndarray,
        qdd: np.ndarray,
        mount_rot: np.ndarray | None = None,
        mount_acc: np.ndarray | None = None,
    ) -> TorqueFeatures:
        """Torque features of a batch of joint states.

        Args:
            q: Joint positions of the dofs, :attr:`dofs` order [rad | m].  # (B, nv)
            qd: Joint velocities.  # (B, nv)
            qdd: Joint accelerations.  # (B, nv)
            mount_rot: The base's orientation in the world (its MuJoCo ``xmat``); required
                unless the base is the world.  # (B, 3, 3)
            mount_acc: The base origin's linear acceleration in the world [m/s^2] (a
                translating mount); default none.  # (B, 3) or (3,)

        Returns:
            Gravity, inverse-dynamics, passive and actuation torques.
        """
        q, qd, qdd = (np.atleast_2d(np.asarray(a, dtype=float)) for a in (q, qd, qdd))
        for name, a in (("q", q), ("qd", qd), ("qdd", qdd)):
            if a.ndim != 2 or a.shape[1] != self.nv or len(a) != len(q):
                raise ValueError(f"{name} must have shape (B, {self.nv}), got {a.shape}")
        batch = len(q)
        gravity = self._gravity_local(batch, mount_rot, None)
        # in the mount's frame a translating mount is gravity minus its acceleration
        effective = (
            gravity if mount_acc is None else self._gravity_local(batch, mount_rot, mount_acc)
        )
        model, data = self.tree.model, self._data
        qpin = q - self.mj.qpos0[self._qpos_rows]  # Pinocchio's hinge/slide coordinate
        out_g, out_id, out_gc = (np.empty((batch, self.nv)) for _ in range(3))
        for b in range(batch):
            model.gravity.linear = gravity[b]
            out_g[b] = pin.computeGeneralizedGravity(model, data, qpin[b])
            model.gravity.linear = effective[b]
            out_id[b] = pin.rnea(model, data, qpin[b], qd[b], qdd[b])
            if self._gravcomp is not None:
                gc = self._gravcomp.model
                gc.gravity.linear = gravity[b]
                out_gc[b] = pin.computeGeneralizedGravity(gc, self._gravcomp_data, qpin[b])
        inverse = out_id + self._armature * qdd
        passive = -self._damping * qd - self._stiffness * (q - self._spring)
        if self._gravcomp is not None:
            passive += np.where(self._passive_gravcomp, out_gc, 0.0)
        return TorqueFeatures(
            gravity=out_g, inverse=inverse, passive=passive, actuation=inverse - passive
        )

    def state_of(self, data: mujoco.MjData) -> tuple[np.ndarray, ...]:
        """``(q, qd, qdd, mount_rot)`` of the dofs from a MuJoCo state after ``mj_forward`` (or
        with ``qacc`` set), one row each; ``mount_rot`` is None for the world-based model."""
        q = data.qpos[self._qpos_rows][None]
        qd, qdd = data.qvel[self.dofs][None], data.qacc[self.dofs][None]
        rot = None if self.base == 0 else data.xmat[self.base].reshape(1, 3, 3).copy()
        return q, qd, qdd, rot
