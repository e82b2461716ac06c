"""The IK problem both solvers share: which joints move, which points reach which targets.

Both solvers minimise the same objective over the optimised joints ``q`` (dof order)::

    sum_t  w_t^2 * |p_t(q) - x_t|^2  +  sum_d  c_d^2 * (q_d - r_d)^2,   lower <= q <= upper

where ``p_t`` is the world position of tip point ``t`` [m], ``x_t`` its target [m], ``w_t`` the
target weight [1/m], ``c_d`` the posture (regulariser) weight of dof ``d`` [1/m] or [1/rad] and
``r_d`` the posture reference. Every joint that is not optimised (an object's free joint, a
locked finger) stays at ``fixed_qpos``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import mujoco
import numpy as np

__all__ = ["IKProblem", "IKProblemError", "IKResult", "TipTarget"]

TARGET_KINDS = ("site", "body")
_OPTIMISABLE = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))


class IKProblemError(ValueError):
    """An IK problem or solver call was given invalid input."""


def _frozen(array: np.ndarray) -> np.ndarray:
    array = np.array(array, dtype=float)
    array.setflags(write=False)
    return array


@dataclass(frozen=True, eq=False)
class TipTarget:
    """A point on the robot that IK moves onto a world target.

    Attributes:
        kind: Frame the point is attached to, ``"site"`` or ``"body"``.
        id: MuJoCo id of that site or body.
        local_offset: Point in the frame's local coordinates [m].  # (3,)
    """

    kind: str
    id: int
    local_offset: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        if self.kind not in TARGET_KINDS:
            raise IKProblemError(f"TipTarget kind {self.kind!r} is unknown; valid: {TARGET_KINDS}")
        offset = np.asarray(self.local_offset, dtype=float)
        if offset.shape != (3,) or not np.all(np.isfinite(offset)):
            raise IKProblemError(
                f"TipTarget local_offset must be 3 finite numbers [m], got {self.local_offset!r}"
            )
        object.__setattr__(self, "id", int(self.id))
        object.__setattr__(self, "local_offset", _frozen(offset))


class IKResult(NamedTuple):
    """Result of an IK solve; leading batch axis ``B`` only for batched calls.

    Attributes:
        q: Optimised joint values, dof order [m | rad].  # (B, n_dof) or (n_dof,)
        tip_error: Distance of each tip point to its target [m].  # (B, n_targets) or (n_targets,)
        iterations: Iterations used.  # (B,) or ()
        converged: Whether every tip error fell below the tolerance.  # (B,) or ()
    """

    q: np.ndarray
    tip_error: np.ndarray
    iterations: np.ndarray
    converged: np.ndarray


@dataclass(frozen=True, eq=False)
class IKProblem:
    """Joints to optimise, tip points to place and the regulariser, on one MuJoCo model.

    Attributes:
        model: The MuJoCo model (any tree of hinge/slide joints; other joints stay fixed).
        qpos_indices: qpos addresses of the optimised hinge/slide joints, in dof order.  # (n_dof,)
        targets: Tip points to place, one per target.
        target_weights: Weight of each target's position error [1/m].  # (n_targets,)
        posture_weights: Regulariser weight per optimised dof [1/m | 1/rad].  # (n_dof,)
        posture_reference: Regulariser reference [m | rad]; default: joint qpos0.  # (n_dof,)
        fixed_qpos: Values of every joint that is not optimised; default ``model.qpos0``.  # (nq,)
    """

    model: mujoco.MjModel
    qpos_indices: np.ndarray
    targets: tuple[TipTarget, ...]
    target_weights: np.ndarray | None = None
    posture_weights: np.ndarray | None = None
    posture_reference: np.ndarray | None = None
    fixed_qpos: np.ndarray | None = None
    joint_ids: np.ndarray = field(init=False)
    dof_indices: np.ndarray = field(init=False)
    lower: np.ndarray = field(init=False)
    upper: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        model = self.model
        qpos_indices = np.asarray(self.qpos_indices, dtype=int).reshape(-1)
        if qpos_indices.size == 0:
            raise IKProblemError("IKProblem needs at least one joint to optimise (qpos_indices)")
        joint_of_qpos = {int(model.jnt_qposadr[j]): j for j in range(model.njnt)}
        joint_ids = []
        for adr in qpos_indices:
            jnt = joint_of_qpos.get(int(adr))
            if jnt is None or int(model.jnt_type[jnt]) not in _OPTIMISABLE:
                valid = sorted(
                    a for a, j in joint_of_qpos.items() if model.jnt_type[j] in _OPTIMISABLE
                )
                raise IKProblemError(
                    f"qpos index {int(adr)} is not a hinge/slide joint address; valid: {valid}"
                )
            joint_ids.append(jnt)
        joint_ids = np.asarray(joint_ids)
        dof_indices = model.jnt_dofadr[joint_ids]
        if len(set(qpos_indices.tolist())) != qpos_indices.size:
            raise IKProblemError(f"qpos_indices contain duplicates: {qpos_indices.tolist()}")
        if np.any(np.diff(dof_indices) <= 0):
            raise IKProblemError(
                f"qpos_indices must follow dof order (increasing), got {qpos_indices.tolist()}"
            )
        targets = tuple(self.targets)
        if not targets or not all(isinstance(t, TipTarget) for t in targets):
            raise IKProblemError("IKProblem targets must be a non-empty sequence of TipTarget")
        for t in targets:
            count = model.nsite if t.kind == "site" else model.nbody
            if not 0 <= t.id < count or (t.kind == "body" and t.id == 0):
                raise IKProblemError(
                    f"TipTarget {t.kind} id {t.id} out of range; valid: "
                    f"{'0' if t.kind == 'site' else '1'}..{count - 1}"
                )
        n_dof, n_targets = qpos_indices.size, len(targets)
        target_weights = self._vector(self.target_weights, n_targets, 1.0, "target_weights")
        posture_weights = self._vector(self.posture_weights, n_dof, 0.0, "posture_weights")
        if np.any(target_weights < 0) or np.any(posture_weights < 0):
            raise IKProblemError("target_weights and posture_weights must be >= 0")
        fixed_qpos = self._vector(self.fixed_qpos, model.nq, None, "fixed_qpos")
        reference = self._vector(
            self.posture_reference, n_dof, model.qpos0[qpos_indices], "posture_reference"
        )
        limited = model.jnt_limited[joint_ids].astype(bool)
        lower = np.where(limited, model.jnt_range[joint_ids, 0], -np.inf)
        upper = np.where(limited, model.jnt_range[joint_ids, 1], np.inf)
        for name, value in (
            ("qpos_indices", qpos_indices),
            ("targets", targets),
            ("target_weights", target_weights),
            ("posture_weights", posture_weights),
            ("posture_reference", reference),
            ("fixed_qpos", fixed_qpos),
            ("joint_ids", joint_ids),
            ("dof_indices", dof_indices),
            ("lower", lower),
            ("upper", upper),
        ):
            if isinstance(value, np.ndarray):
                value = value.copy() if value.dtype.kind == "i" else _frozen(value)
                value.setflags(write=False)
            object.__setattr__(self, name, value)

    def _vector(self, value, size: int, default, name: str) -> np.ndarray:
        if value is None:
            value = self.model.qpos0 if default is None else default
        array = np.asarray(value, dtype=float)
        if array.ndim == 0:
            array = np.full(size, float(array))
        if array.shape != (size,) or not np.all(np.isfinite(array)):
            raise IKProblemError(f"{name} must be {size} finite numbers, got shape {array.shape}")
        return np.array(array, dtype=float)

    @classmethod
    def from_names(
        cls,
        model: mujoco.MjModel,
        joint_names: Sequence[str],
        site_names: Sequence[str],
        **kwargs,
    ) -> IKProblem:
        """Build a problem from joint and site names (joints are sorted into dof order).

        Args:
            model: The MuJoCo model.
            joint_names: Hinge/slide joints to optimise.
            site_names: Sites whose origins are the tip points.
            **kwargs: Remaining :class:`IKProblem` fields (weights, reference, fixed_qpos); a
                per-dof field is given in the order of ``joint_names``.
        """
        ids = [_name_to_id(model, mujoco.mjtObj.mjOBJ_JOINT, n, "joint") for n in joint_names]
        order = np.argsort(model.jnt_dofadr[ids], kind="stable")
        for key in ("posture_weights", "posture_reference"):
            if key in kwargs and np.ndim(kwargs[key]) == 1:
                kwargs[key] = np.asarray(kwargs[key], dtype=float)[order]
        targets = tuple(
            TipTarget("site", _name_to_id(model, mujoco.mjtObj.mjOBJ_SITE, n, "site"))
            for n in site_names
        )
        qpos = model.jnt_qposadr[np.asarray(ids)[order]]
        return cls(model=model, qpos_indices=qpos, targets=targets, **kwargs)

    @property
    def n_dof(self) -> int:
        """Number of optimised dofs."""
        return int(self.qpos_indices.size)

    @property
    def n_targets(self) -> int:
        """Number of tip targets."""
        return len(self.targets)

    def full_qpos(self, q: np.ndarray) -> np.ndarray:
        """Insert optimised joint values into ``fixed_qpos``.

        Args:
            q: Optimised joint values.  # (n_dof,) or (B, n_dof)

        Returns:
            Full model configuration.  # (nq,) or (B, nq)
        """
        q = np.asarray(q, dtype=float)
        full = np.broadcast_to(self.fixed_qpos, q.shape[:-1] + (self.model.nq,)).copy()
        full[..., self.qpos_indices] = q
        return full

    def clip(self, q: np.ndarray) -> np.ndarray:
        """Clip joint values into the joint limits.  # same shape as q"""
        return np.clip(q, self.lower, self.upper)


def _name_to_id(model: mujoco.MjModel, obj: mujoco.mjtObj, name: str, what: str) -> int:
    idx = mujoco.mj_name2id(model, obj, name)
    if idx < 0:
        raise IKProblemError(f"model has no {what} named {name!r}")
    return idx
