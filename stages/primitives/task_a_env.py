"""The Task-A skill environment: the hand above the table, one object resting on it, to be
grasped, lifted to the skill's height and held (PourMug: also tilted into a pouring pose).

Per episode (:meth:`TaskAEnv.reset`) the object is placed on the table at a uniformly drawn
offset from the table centre (``object_range``) and the hand starts open, at its zero wrist pose
(12 cm above the table, 15 cm behind the centre) jittered by ``start_range``. One action (the
hand's 28-D ``(p, r, q)`` joint targets) is held for ``control_dt``.

The observation (:data:`OBS_DIM` = 37 numbers) is the joint state, the task geometry and the
episode clock:

=========  =====================================================================
0:6        wrist joints (tx, ty, tz [m], rx, ry, rz [rad])
6:28       finger joint angles [rad] (the hand spec's finger-joint order)
28:31      object position in the palm frame [m]
31:35      object orientation in the palm frame (quaternion w, x, y, z; w >= 0)
35         object height above its resting height [m]
36         seconds since the episode began (the phase clock: the expert's phases are
           timed, and without it a two-observation policy cannot tell a hand that has
           to start moving, or to lift after the squeeze, from one that has to wait)
=========  =====================================================================

Success (:meth:`TaskAEnv.success`): the object is at least ``lift_fraction`` of the skill's lift
height above its resting height, touched by at least ``min_fingers`` fingers, moving slower than
``max_speed``, and (PourMug) its axis tilted at least ``lift_fraction`` of the skill's tilt. An
episode is *held* (:attr:`TaskAEnv.held`) once success has lasted ``hold_steps`` control steps.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import mujoco
import numpy as np

from stages.held.fingers import finger_forces, object_pose
from stages.held.recording import EpisodeRecorder
from stages.held.scene import scene_tools
from stages.held.skills import Skill
from stages.primitives.skill import SkillEnv, SkillError

__all__ = ["OBS_DIM", "TaskAEnv"]

OBS_DIM = 37


class TaskAEnv(SkillEnv):
    """One Task-A skill on one object (see the module docstring).

    Args:
        scene_cfg: the contacts stage's scene config (hand, table, simulation).
        skill: the Task-A skill (object, lift height, tilt).
        object_dir: the object's decompose directory (object.xml, props.json).
        control_dt: seconds per action (a whole number of simulation steps).
        max_steps: control steps before an episode times out.
        object_range: half-widths of the object's uniform x, y offset [m].
        start_range: half-widths of the wrist's start offset (x, y, z) [m].
        hold_steps: control steps success must last for the episode to count as held.
        lift_fraction: fraction of lift height (and tilt) success needs.
        min_fingers: fingers that must touch the object.
        max_speed: object speed below which it counts as held still [m/s].
        references: privileged, for the expert: the reference actions (final targets of
            grasp, squeeze, lift and tilt, object at rest at the table centre) of held states
            of the skill (the held_states stage's library).  # (n, n_action)
        contact_force: normal force above which a finger touches [N].
    """

    task = "A"

    def __init__(
        self,
        scene_cfg,
        skill: Skill,
        object_dir: str | Path,
        references: np.ndarray,
        *,
        control_dt: float = 0.02,
        max_steps: int = 150,
        object_range: tuple[float, float] = (0.04, 0.04),
        start_range: tuple[float, float, float] = (0.02, 0.02, 0.01),
        hold_steps: int = 10,
        lift_fraction: float = 0.7,
        min_fingers: int = 2,
        max_speed: float = 0.05,
        contact_force: float = 0.05,
    ):
        object_xml = Path(object_dir) / "object.xml"
        if not object_xml.is_file():
            raise SkillError(f"{skill.name}: object directory {object_dir} has no object.xml")
        self.name = skill.name
        self.skill = skill
        self.scene_cfg = scene_cfg
        self.object_xml = str(object_xml)
        self.scene, self.fmap, _ = scene_tools(scene_cfg, self.object_xml)
        self.data = mujoco.MjData(self.scene.model)
        dt = self.scene.model.opt.timestep
        self.substeps = max(1, int(round(control_dt / dt)))
        self.control_dt = self.substeps * dt
        self.max_steps = int(max_steps)
        self.object_range = np.asarray(object_range, dtype=np.float64)
        self.start_range = np.asarray(start_range, dtype=np.float64)
        self.hold_steps = int(hold_steps)
        self.lift_fraction = float(lift_fraction)
        self.min_fingers = int(min_fingers)
        self.max_speed = float(max_speed)
        refs = np.asarray(references, dtype=np.float64)
        if refs.ndim != 2 or len(refs) == 0 or refs.shape[1] != self.action_dim:
            raise SkillError(
                f"{skill.name}: references must be (n >= 1, {self.action_dim}) held-state "
                f"reference actions, got shape {refs.shape}"
            )
        self.references = refs
        self.contact_force = float(contact_force)
        self.lo, self.hi = self.scene.action_range()
        self._scratch = mujoco.MjData(self.scene.model)
        self.on_substep = None  # called with data after every simulation step (a recorder)
        self.t = 0
        self.streak = 0
        self.max_height = 0.0
        self._verdict: tuple[int, str] | None = None
        self.start_action = np.zeros(self.action_dim)
        self.object_offset = np.zeros(2)
        self.expert_rng = np.random.default_rng(0)

    @property
    def obs_dim(self) -> int:
        return OBS_DIM

    @property
    def rest_pose(self) -> np.ndarray:
        """The object's resting pose this episode (x, y, z, qw, qx, qy, qz).  # (7,)"""
        pose = self.scene.object_rest_pose.copy()
        pose[:2] += self.object_offset
        return pose

    def reset(self, rng: np.random.Generator) -> np.ndarray:
        self.object_offset = rng.uniform(-1.0, 1.0, 2) * self.object_range
        wrist = np.zeros(6)
        wrist[:3] = rng.uniform(-1.0, 1.0, 3) * self.start_range
        self.expert_rng = np.random.default_rng(rng.integers(0, 2**63))
        open_q = self.scene.hand.pose_vector("open")
        self.scene.reset(self.data, q=open_q, wrist=wrist, object_pose=self.rest_pose)
        self.start_action = np.concatenate([wrist, open_q])
        self.t, self.streak, self.max_height = 0, 0, 0.0
        self._verdict = None  # (t, failure_reason) of the last step
        return self.observation()

    def step(self, action: np.ndarray) -> np.ndarray:
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (self.action_dim,):
            raise SkillError(
                f"{self.name}: action shape {action.shape}, expected ({self.action_dim},)"
            )
        self.scene.set_action(self.data, np.clip(action, self.lo, self.hi))
        for _ in range(self.substeps):
            mujoco.mj_step(self.scene.model, self.data)
            if self.on_substep is not None:
                self.on_substep(self.data)
        self.t += 1
        self.max_height = max(self.max_height, self.height())
        self._verdict = None
        reason = self.failure_reason()
        self._verdict = (self.t, reason)  # the state is fixed until the next step or reset
        self.streak = self.streak + 1 if reason == "" else 0
        return self.observation()

    @property
    def held(self) -> bool:
        """Success has lasted ``hold_steps`` control steps."""
        return self.streak >= self.hold_steps

    @property
    def done(self) -> bool:
        """The episode is over: held, timed out or numerically broken."""
        return self.held or self.t >= self.max_steps or not self._finite()

    def height(self) -> float:
        """Object height above its resting height [m]."""
        return float(object_pose(self.scene, self.data)[2] - self.scene.object_rest_pose[2])

    def tilt(self) -> float:
        """Angle of the object's z axis from the world's [rad]."""
        mat = self.data.xmat[self.scene.object_body_id].reshape(3, 3)
        return float(np.arccos(np.clip(mat[2, 2], -1.0, 1.0)))

    def recorder(self, path: Path, metadata: Mapping[str, str]) -> EpisodeRecorder:
        """An MCAP recorder of this environment's episodes (set it as ``on_substep``)."""
        return EpisodeRecorder(path, self.scene, self.fmap, metadata)

    def observation(self) -> np.ndarray:
        d, s = self.data, self.scene
        palm = s.palm_body_id
        rot = d.xmat[palm].reshape(3, 3)
        pose = object_pose(s, d)
        rel_pos = rot.T @ (pose[:3] - d.xpos[palm])
        rel_mat = rot.T @ d.xmat[s.object_body_id].reshape(3, 3)
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, rel_mat.reshape(-1))
        if quat[0] < 0:
            quat = -quat
        return np.concatenate(
            [
                d.qpos[s.wrist_qpos_adr],
                d.qpos[s.finger_qpos_adr],
                rel_pos,
                quat,
                [self.height(), self.t * self.control_dt],
            ]
        )

    def _touching(self) -> int:
        forces = finger_forces(self.scene, self.data, self.fmap)
        return int(np.sum(forces > self.contact_force))

    def _speed(self) -> float:
        adr = self.scene.object_dof_adr
        return float(np.linalg.norm(self.data.qvel[adr : adr + 3]))

    def _finite(self) -> bool:
        return bool(np.all(np.isfinite(self.data.qpos)))

    def progress(self) -> float:
        lift = float(np.clip(self.height() / self.skill.lift_height, 0.0, 1.0))
        if self.skill.tilt == 0.0:
            return lift
        tilt = float(np.clip(self.tilt() / abs(self.skill.tilt), 0.0, 1.0))
        return 0.5 * (lift + tilt)

    def success(self) -> bool:
        return self.failure_reason() == ""

    def failure_reason(self) -> str:
        if self._verdict is not None and self._verdict[0] == self.t:
            return self._verdict[1]
        if not self._finite():
            return "unstable"
        height, need = self.height(), self.lift_fraction * self.skill.lift_height
        touching = self._touching()
        if height < need:
            if self.max_height >= 0.5 * self.skill.lift_height:
                return "dropped"
            return "not_lifted" if touching >= self.min_fingers else "not_grasped"
        if touching < self.min_fingers:
            return "not_grasped"
        if self.skill.tilt != 0.0 and self.tilt() < self.lift_fraction * abs(self.skill.tilt):
            return "not_tilted"
        if self._speed() > self.max_speed:
            return "moving"
        return ""
