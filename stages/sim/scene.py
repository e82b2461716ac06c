"""Tabletop scene builder: table, one object from a decompose artifact, the hand, a goal marker.

:func:`build_scene` assembles the scene with ``mujoco.MjSpec`` (attach, no XML string pasting),
so the same arguments always give an identical model. The object is placed so that its lowest
collision point rests on the table top. A hand without its own wrist is mounted on the actuated
6-DoF wrist of :mod:`stages.sim.wrist_mount`. The returned :class:`Scene` holds the model and the
index arrays every stage needs (wrist and finger actuator ids, joint addresses, fingertip bodies,
pad sites, object and table ids).

World frame: z up, the table top centred at (0, 0, ``table.height``); the hand starts above the
table at ``hand_pos`` with the palm facing down and the fingers pointing along +x.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from stages.sim.fixture_mjcf import FIXTURE_ROOT, attach_fixtures, fixture_prefix
from stages.sim.hand_spec import MOUNT_WRIST_JOINTS, HandSpec, hand_mjspec
from stages.sim.object_mjcf import SceneError, load_object_spec, lowest_point
from stages.sim.scene_parts import add_goal_marker, add_table, check_clear_at_reset, mount_hand
from stages.sim.wrist_mount import DEFAULT_WRIST_GAINS, WristGains

__all__ = [
    "OBJECT_PREFIX",
    "Scene",
    "SceneError",
    "SimParams",
    "TableParams",
    "build_scene",
    "load_object_spec",
]

_CONES = {"pyramidal": mujoco.mjtCone.mjCONE_PYRAMIDAL, "elliptic": mujoco.mjtCone.mjCONE_ELLIPTIC}
_INTEGRATORS = {
    "euler": mujoco.mjtIntegrator.mjINT_EULER,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
    "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
    "rk4": mujoco.mjtIntegrator.mjINT_RK4,
}
_SOLVERS = {"newton": mujoco.mjtSolver.mjSOL_NEWTON, "cg": mujoco.mjtSolver.mjSOL_CG}
OBJECT_PREFIX = "object/"
"""Prefix of every name that comes from the object MJCF (its body is ``object/object``)."""


def _choice(value: str, table: dict, key: str) -> None:
    if value not in table:
        raise SceneError(f"{key} must be one of {sorted(table)}, got {value!r}")


@dataclass(frozen=True)
class TableParams:
    """The table.

    Attributes:
        size: table top extents along x and y [m].
        height: height of the table top above the floor [m].
        friction: sliding, torsional and rolling friction of the table surface; the table has
            contact priority, so these are the coefficients of every contact with it.
    """

    size: tuple[float, float] = (0.8, 0.8)
    height: float = 0.4
    friction: tuple[float, float, float] = (0.8, 0.005, 0.0001)

    def __post_init__(self):
        if len(self.size) != 2 or min(self.size) <= 0:
            raise SceneError(f"table size must be two positive extents [m], got {self.size}")
        if self.height <= 0:
            raise SceneError(f"table height must be > 0 [m], got {self.height}")
        if len(self.friction) != 3 or min(self.friction) < 0 or self.friction[0] <= 0:
            raise SceneError(
                f"table friction must be (sliding > 0, torsional >= 0, rolling >= 0), "
                f"got {self.friction}"
            )


@dataclass(frozen=True)
class SimParams:
    """Simulation options.

    Attributes:
        timestep: physics timestep [s].
        cone: friction cone, "pyramidal" or "elliptic".
        impratio: ratio of frictional to normal constraint impedance.
        iterations: maximum main solver iterations.
        ls_iterations: maximum line-search iterations.
        solver: "newton" or "cg".
        integrator: "implicitfast", "implicit", "euler" or "rk4".
        hand_gravcomp: compensate gravity on every hand body (the arm carries the hand).
        multiccd: multiple contact points for convex-convex collisions (slower, smoother).
    """

    timestep: float = 0.002
    cone: str = "pyramidal"
    impratio: float = 1.0
    iterations: int = 50
    ls_iterations: int = 20
    solver: str = "newton"
    integrator: str = "implicitfast"
    hand_gravcomp: bool = True
    multiccd: bool = False

    def __post_init__(self):
        if not 0 < self.timestep <= 0.02:
            raise SceneError(f"timestep must be in (0, 0.02] [s], got {self.timestep}")
        _choice(self.cone, _CONES, "cone")
        _choice(self.integrator, _INTEGRATORS, "integrator")
        _choice(self.solver, _SOLVERS, "solver")
        if self.impratio < 1:
            raise SceneError(f"impratio must be >= 1, got {self.impratio}")
        if self.iterations < 1 or self.ls_iterations < 1:
            raise SceneError("iterations and ls_iterations must be >= 1")


@dataclass(frozen=True, eq=False)
class Scene:
    """A compiled tabletop scene and the indices the stages use.

    Attributes:
        model: the compiled model.
        hand: the hand spec it was built from.
        actuator_ids: actuator ids, the 6 wrist actuators then the finger actuators (in
            spec.finger_actuators order; :meth:`action_ctrl` gives their targets).  # (6 + A,)
        wrist_qpos_adr: qpos addresses of the 6 wrist joints.  # (6,)
        wrist_dof_adr: dof addresses of the 6 wrist joints.  # (6,)
        finger_qpos_adr: qpos addresses of the finger joints (spec.finger_joints order).  # (J,)
        finger_dof_adr: dof addresses of the finger joints.  # (J,)
        tip_body_ids: fingertip body ids in finger order.  # (F,)
        pad_site_ids: pad site ids in finger order.  # (F,)
        palm_body_id: palm body id.
        table_geom_id: the table top geom.
        object_body_id: the object body, or -1 without an object.
        object_qpos_adr: qpos address of the object freejoint (pos, quat), or -1.
        object_dof_adr: dof address of the object freejoint, or -1.
        object_rest_pose: (x, y, z, qw, qx, qy, qz) of the object resting on the table.  # (7,)
        goal_mocap_id: mocap index of the goal marker, or -1.
        hand_pos: world position of the wrist origin at zero wrist action [m].  # (3,)
        fixture_body_ids: root body id of each attached fixture (``build_scene``'s
            ``fixtures`` order; empty without fixtures).  # (K,)
    """

    model: mujoco.MjModel
    hand: HandSpec
    actuator_ids: np.ndarray
    wrist_qpos_adr: np.ndarray
    wrist_dof_adr: np.ndarray
    finger_qpos_adr: np.ndarray
    finger_dof_adr: np.ndarray
    tip_body_ids: np.ndarray
    pad_site_ids: np.ndarray
    palm_body_id: int
    table_geom_id: int
    object_body_id: int
    object_qpos_adr: int
    object_dof_adr: int
    object_rest_pose: np.ndarray
    goal_mocap_id: int
    hand_pos: np.ndarray
    fixture_body_ids: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))

    @property
    def table_top(self) -> float:
        """Height of the table top [m]."""
        gid = self.table_geom_id
        return float(self.model.geom_pos[gid, 2] + self.model.geom_size[gid, 2])

    def pose_ctrl(self, data: mujoco.MjData, q: np.ndarray, wrist=None) -> np.ndarray:
        """Action that holds a hand configuration: the wrist values then the joint angles (the
        action is joint space for every hand).

        Uses ``data`` as scratch: it leaves the hand at ``q`` and calls
        ``mj_kinematics``/``mj_transmission``.

        Args:
            data: data of this scene.
            q: finger joint angles in spec.finger_joints order [rad].  # (J,)
            wrist: wrist joint values (tx, ty, tz [m], rx, ry, rz [rad]); zeros if None.  # (6,)

        Returns:
            (n_action,) action vector.
        """
        wrist = np.zeros(6) if wrist is None else np.asarray(wrist, dtype=np.float64)
        q = np.asarray(q, dtype=np.float64)
        self._place(data, q, wrist)
        return np.concatenate([wrist, q])

    def _place(self, data: mujoco.MjData, q: np.ndarray, wrist: np.ndarray) -> None:
        data.qpos[self.finger_qpos_adr] = q
        data.qpos[self.wrist_qpos_adr] = wrist
        mujoco.mj_kinematics(self.model, data)
        mujoco.mj_comPos(self.model, data)
        mujoco.mj_tendon(self.model, data)
        mujoco.mj_transmission(self.model, data)

    def action_ctrl(self, action: np.ndarray) -> np.ndarray:
        """Actuator targets (``actuator_ids`` order) of actions: the wrist dimensions as they
        are, the finger joint targets mapped by the spec's coupling.

        Args:
            action: actions in the spec's layout.  # (..., n_action)

        Returns:
            Targets of ``actuator_ids``.  # (..., 6 + A)
        """
        action = np.asarray(action, dtype=np.float64)
        if self.hand.direct:
            return action
        fingers = self.hand.finger_ctrl(action[..., 6:])
        return np.concatenate([action[..., :6], fingers], axis=-1)

    def action_range(self) -> tuple[np.ndarray, np.ndarray]:
        """Per action dimension, the (low, high) its target is clipped to: the control range of
        the actuator that drives it alone (wrist, direct joints; +-inf when unlimited), or the
        joint's range for a joint driven through a coupled tendon.  # (n_action,), (n_action,)"""
        m, ids = self.model, self.actuator_ids
        limited = m.actuator_ctrllimited[ids].astype(bool)
        lo = np.where(limited, m.actuator_ctrlrange[ids, 0], -np.inf)
        hi = np.where(limited, m.actuator_ctrlrange[ids, 1], np.inf)
        if self.hand.direct:
            return lo, hi
        out_lo, out_hi = np.empty(self.hand.n_action), np.empty(self.hand.n_action)
        out_lo[:6], out_hi[:6] = lo[:6], hi[:6]
        ranges = self.hand.joint_ranges
        for k, joint in enumerate(self.hand.finger_joints):
            out_lo[6 + k], out_hi[6 + k] = ranges[joint]
        for a, terms in enumerate(self.hand.coupling):
            if len(terms) == 1 and terms[0][1] == 1.0:  # a joint actuator of its own
                out_lo[6 + terms[0][0]], out_hi[6 + terms[0][0]] = lo[6 + a], hi[6 + a]
        return out_lo, out_hi

    def set_action(self, data: mujoco.MjData, action: np.ndarray) -> None:
        """Write an action vector (p [m], r [rad], q joint targets) into ``data.ctrl``.

        Args:
            data: data of this scene.
            action: (n_action,) action in the spec's layout.
        """
        data.ctrl[self.actuator_ids] = self.action_ctrl(action)

    def reset(
        self,
        data: mujoco.MjData,
        q: np.ndarray | None = None,
        wrist: np.ndarray | None = None,
        object_pose: np.ndarray | None = None,
    ) -> None:
        """Reset ``data``: hand at ``q`` (open pose if None) with matching ctrl, object at rest.

        Args:
            data: data of this scene.
            q: finger joint angles [rad].  # (J,)
            wrist: wrist joint values.  # (6,)
            object_pose: (x, y, z, qw, qx, qy, qz); the resting pose if None.  # (7,)
        """
        mujoco.mj_resetData(self.model, data)
        q = self.hand.pose_vector("open") if q is None else np.asarray(q, dtype=np.float64)
        target = self.pose_ctrl(data, q, wrist)
        # actuators outside the action (e.g. a hand's own wrist) hold their current length
        data.ctrl[:] = data.actuator_length / self.model.actuator_gear[:, 0]
        self.set_action(data, target)
        if self.object_qpos_adr >= 0:
            pose = self.object_rest_pose if object_pose is None else object_pose
            data.qpos[self.object_qpos_adr : self.object_qpos_adr + 7] = pose
        mujoco.mj_forward(self.model, data)


def _names_of(spec_items) -> list[str]:
    return [x.name for x in spec_items]


def build_scene(
    hand: HandSpec,
    object_xml: Path | None,
    table: TableParams = TableParams(),
    sim: SimParams = SimParams(),
    goal: bool = True,
    object_xy: tuple[float, float] = (0.0, 0.0),
    hand_pos: tuple[float, float, float] | None = None,
    wrist_gains: WristGains = DEFAULT_WRIST_GAINS,
    fixtures: Sequence[tuple[Path, Sequence[float]]] = (),
) -> Scene:
    """Build the tabletop scene.

    Args:
        hand: hand spec.
        object_xml: object.xml of a decompose artifact, or None for an empty table.
        table: table parameters.
        sim: simulation options.
        goal: add a mocap goal marker (visual only, collides with nothing).
        object_xy: object position on the table top [m].
        hand_pos: wrist origin at zero wrist action [m]; default 0.15 m behind and 0.12 m above
            the table centre.
        wrist_gains: gains of the mounted wrist (used only when the hand has no wrist).
        fixtures: (fixture MJCF, world pose) pairs attached under ``fixture/``, ``fixture1/``,
            ... (:mod:`stages.sim.fixture_mjcf`).

    Returns:
        The compiled scene.
    """
    top = table.height
    if hand_pos is None:
        hand_pos = (-0.15, 0.0, top + 0.12)
    # the hand MJCF is the base spec, so hand names stay as the hand spec gives them
    scene = hand_mjspec(hand.mjcf, hand.added_sites, hand.finger_actuators, hand.gain_scale)
    scene.modelname = f"tabletop_{hand.name}"
    mount_hand(scene, hand, sim.hand_gravcomp, hand_pos, wrist_gains)
    _set_options(scene.option, sim)
    scene.stat.center = [0.0, 0.0, top]
    scene.stat.extent = 0.6
    add_table(scene.worldbody, table)
    rest = np.zeros(7)
    if object_xml is not None:
        obj = load_object_spec(Path(object_xml))
        zmin = lowest_point(obj)
        rest = np.array([object_xy[0], object_xy[1], top - zmin, 1.0, 0.0, 0.0, 0.0])
        obj_frame = scene.worldbody.add_frame(pos=rest[:3].tolist())
        scene.attach(obj, frame=obj_frame, prefix=OBJECT_PREFIX)
    attach_fixtures(scene, fixtures)
    if goal:
        add_goal_marker(scene.worldbody, top)
    try:
        model = scene.compile()
    except ValueError as exc:
        raise SceneError(f"scene for hand {hand.name!r} does not compile: {exc}") from None
    out = _index(model, hand, rest, np.asarray(hand_pos, dtype=np.float64), len(fixtures))
    check_clear_at_reset(out)
    return out


def _set_options(opt: mujoco.MjOption, sim: SimParams) -> None:
    """The simulation options of ``sim`` on the spec's ``opt``."""
    opt.timestep = sim.timestep
    opt.cone = _CONES[sim.cone]
    opt.impratio = sim.impratio
    opt.iterations = sim.iterations
    opt.ls_iterations = sim.ls_iterations
    opt.solver = _SOLVERS[sim.solver]
    opt.integrator = _INTEGRATORS[sim.integrator]
    if sim.multiccd:
        opt.enableflags |= int(mujoco.mjtEnableBit.mjENBL_MULTICCD)


def _index(
    model: mujoco.MjModel, hand: HandSpec, rest: np.ndarray, hand_pos, n_fixtures: int = 0
) -> Scene:
    def oid(objtype, name):
        i = mujoco.mj_name2id(model, objtype, name)
        if i < 0:
            raise SceneError(f"scene has no {objtype.name[6:].lower()} {name!r}")
        return i

    J, A, B, S = (
        mujoco.mjtObj.mjOBJ_JOINT,
        mujoco.mjtObj.mjOBJ_ACTUATOR,
        mujoco.mjtObj.mjOBJ_BODY,
        mujoco.mjtObj.mjOBJ_SITE,
    )
    wrist = hand.wrist_joints or MOUNT_WRIST_JOINTS
    wj = np.array([oid(J, j) for j in wrist])
    fj = np.array([oid(J, j) for j in hand.finger_joints])
    obj = mujoco.mj_name2id(model, B, OBJECT_PREFIX + "object")
    obj_jnt = model.body_jntadr[obj] if obj >= 0 else -1
    goal = mujoco.mj_name2id(model, B, "goal")
    return Scene(
        model=model,
        hand=hand,
        actuator_ids=np.array([oid(A, a) for a in hand.actuators]),
        wrist_qpos_adr=model.jnt_qposadr[wj],
        wrist_dof_adr=model.jnt_dofadr[wj],
        finger_qpos_adr=model.jnt_qposadr[fj],
        finger_dof_adr=model.jnt_dofadr[fj],
        tip_body_ids=np.array([oid(B, f.tip_body) for f in hand.fingers]),
        pad_site_ids=np.array([oid(S, f.pad_site) for f in hand.fingers]),
        palm_body_id=oid(B, hand.palm_body),
        table_geom_id=oid(mujoco.mjtObj.mjOBJ_GEOM, "table"),
        object_body_id=int(obj),
        object_qpos_adr=int(model.jnt_qposadr[obj_jnt]) if obj_jnt >= 0 else -1,
        object_dof_adr=int(model.jnt_dofadr[obj_jnt]) if obj_jnt >= 0 else -1,
        object_rest_pose=rest,
        goal_mocap_id=int(model.body_mocapid[goal]) if goal >= 0 else -1,
        hand_pos=hand_pos,
        fixture_body_ids=np.array(
            [oid(B, fixture_prefix(k) + FIXTURE_ROOT) for k in range(n_fixtures)], dtype=int
        ),
    )
