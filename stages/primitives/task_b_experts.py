"""Privileged scripted experts of the Task-B skills (issue 27).

Both read the fixture's true geometry from the simulator (its action site, the hinge's anchor and
axis) and command dexforge's 28-D action ``(p, r, q)``: the fingers hold one posture per skill
and the wrist moves a *control point* of the hand (the index fingertip, or the hooked fingers'
middle-distal joints) along waypoints at a bounded speed.

- :class:`PressExpert` (PushButton, TurnOnSwitch): index finger pointing down, the others
  curled; the fingertip goes above the press site, then down past the click/over-centre point.
- :class:`HookExpert` (OpenDoor, OpenMicrowave): three fingers curled into a hook (the little
  finger curled away); the hook goes above the gap behind the bar pull, drops into it, then
  pulls the handle along the hinge's arc (the hand yawing with the door) a little ahead of the
  door's current angle.

With fingers locked (:mod:`stages.primitives.locking`, ``env.locked``), an expert labels the
locked joints with their locked targets, and the hook's control point is the free hook fingers'
(:meth:`HookExpert.can_lock`: two of ff, mf, rf stay free; :meth:`PressExpert.can_lock`: ff).
"""

from __future__ import annotations

import mujoco
import numpy as np

from stages.primitives.skill import Expert
from stages.primitives.task_b_env import FixtureEnv

__all__ = ["ButtonExpert", "HookExpert", "PressExpert", "SwitchExpert"]

_HOOK_FINGERS = ("ff", "mf", "rf")


def _rz(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rotate_about(p: np.ndarray, anchor: np.ndarray, axis: np.ndarray, angle: float) -> np.ndarray:
    quat = np.zeros(4)
    mujoco.mju_axisAngle2Quat(quat, axis, angle)
    out = np.zeros(3)
    mujoco.mju_rotVecQuat(out, p - anchor, quat)
    return anchor + out


class _WaypointExpert(Expert):
    """Moves the hand's control point toward a target at a bounded speed; subclasses choose the
    finger posture, the control point and the target of each phase."""

    posture: dict[str, float] = {}

    def reset(self, env: FixtureEnv) -> None:
        scene = env.scene
        self.lock = env.locked  # fingers held curled this episode (None: none)
        self.q = scene.hand.pose_vector("open").copy()
        for k, joint in enumerate(scene.hand.finger_joints):
            self.q[k] = self.posture.get(joint, self.q[k])
        if self.lock is not None:  # the labels on locked joints are what the env executes
            self.q[self.lock.index] = self.lock.q
        scratch = mujoco.MjData(scene.model)
        scene.pose_ctrl(scratch, self.q)
        self.offset = self._point(env, scratch) - scene.hand_pos  # wrist frame at zero rotation
        self.wrist = env.data.qpos[scene.wrist_qpos_adr].copy()
        self.phase = 0
        self.yaw0 = float(env.pose[2])

    def _point(self, env: FixtureEnv, data: mujoco.MjData) -> np.ndarray:
        raise NotImplementedError

    def _move(self, env: FixtureEnv, target: np.ndarray, yaw: float, speed: float) -> float:
        """Step the commanded wrist toward the pose that puts the control point at ``target``
        with the hand yawed by ``yaw``; returns the remaining distance [m]."""
        goal = target - env.scene.hand_pos - _rz(yaw) @ self.offset
        step = speed * env.control_dt
        delta = goal - self.wrist[:3]
        dist = float(np.linalg.norm(delta))
        self.wrist[:3] += delta if dist <= step else delta * (step / dist)
        dyaw = yaw - self.wrist[5]
        self.wrist[5] += float(np.clip(dyaw, -1.5 * env.control_dt, 1.5 * env.control_dt))
        return max(dist - step, 0.0) + abs(dyaw) * 0.05

    def act(self, env: FixtureEnv) -> np.ndarray:
        self._plan(env)
        return np.concatenate([self.wrist, self.q])

    def _plan(self, env: FixtureEnv) -> None:
        raise NotImplementedError


class PressExpert(_WaypointExpert):
    """Press down on the fixture's press site with the index fingertip.

    Attributes:
        hover: height of the fingertip above the site before pressing [m].
        depth: how far below the site's rest position the fingertip is driven [m].
    """

    posture = {
        "FFJ3": 1.45, "FFJ2": 0.1, "FFJ1": 0.05,
        "MFJ3": 1.4, "MFJ2": 1.5, "MFJ1": 1.2,
        "RFJ3": 1.4, "RFJ2": 1.5, "RFJ1": 1.2,
        "LFJ3": 1.4, "LFJ2": 1.5, "LFJ1": 1.2,
        "THJ4": 0.35, "THJ5": 0.3,
    }  # fmt: skip
    hover = 0.04
    depth = 0.02
    press_speed = 0.06

    def reset(self, env: FixtureEnv) -> None:
        super().reset(env)
        self.site0 = env.site_pos()

    @classmethod
    def can_lock(cls, fingers: frozenset[str]) -> bool:
        return "ff" not in fingers  # the index finger presses

    def _point(self, env, data):
        # the index fingertip: its tip site where the hand has one (dexforge's ``fftip``),
        # otherwise its pad site
        finger = env.scene.hand.fingers[0]
        m, site = env.scene.model, mujoco.mjtObj.mjOBJ_SITE
        sid = mujoco.mj_name2id(m, site, finger.name + "tip")
        return data.site_xpos[sid if sid >= 0 else mujoco.mj_name2id(m, site, finger.pad_site)]

    def _plan(self, env: FixtureEnv) -> None:
        if self.phase == 0:
            if self._move(env, self.site0 + [0, 0, self.hover], 0.0, 0.3) < 2e-3:
                self.phase = 1
        else:
            self._move(env, self.site0 - [0, 0, self.depth], 0.0, self.press_speed)


class ButtonExpert(PressExpert):
    """PushButton: drive the fingertip 6 mm past the plunger's 10 mm travel."""

    depth = 0.016


class SwitchExpert(PressExpert):
    """TurnOnSwitch: the press end drops ~10 mm from off to on; drive 2 mm past it."""

    depth = 0.012


class HookExpert(_WaypointExpert):
    """Hook the bar pull and swing the door open along its hinge arc.

    Attributes:
        hover: height of the hook above the grip site before dropping in [m].
        sink: how far below the bar's centre the hook settles [m].
        lead: how far ahead of the door's angle the pull target runs [rad].
        rate: angular speed of the pull target [rad/s].
    """

    posture = {
        "FFJ4": 0.0, "FFJ3": 0.0, "FFJ2": 1.4, "FFJ1": 0.3,
        "MFJ4": 0.0, "MFJ3": 0.0, "MFJ2": 1.4, "MFJ1": 0.3,
        "RFJ4": 0.0, "RFJ3": 0.0, "RFJ2": 1.4, "RFJ1": 0.3,
        "LFJ4": 0.0, "LFJ3": 1.3, "LFJ2": 1.4, "LFJ1": 1.0,
        "THJ4": 0.35,
    }  # fmt: skip
    hover = 0.07
    sink = 0.004
    lead = 0.25
    rate = 0.6

    def reset(self, env: FixtureEnv) -> None:
        super().reset(env)
        self.target_angle = env.q
        self.overshoot = 0.12

    @classmethod
    def can_lock(cls, fingers: frozenset[str]) -> bool:
        return len(set(_HOOK_FINGERS) - fingers) >= 2  # a hook of two fingers pulls too

    def _point(self, env, data):
        # the free hook fingers' middle-distal joints
        locked = () if self.lock is None else self.lock.fingers
        hook = [f for f in env.scene.hand.fingers if f.name in _HOOK_FINGERS]
        bodies = [f.tip_body for f in hook if f.name not in locked]
        ids = [mujoco.mj_name2id(env.scene.model, mujoco.mjtObj.mjOBJ_BODY, b) for b in bodies]
        return data.xpos[ids].mean(axis=0)

    def _hinge(self, env: FixtureEnv) -> tuple[np.ndarray, np.ndarray]:
        jid = env.scene.model.dof_jntid[env._dadr]
        return env.data.xanchor[jid].copy(), env.data.xaxis[jid].copy()

    def _plan(self, env: FixtureEnv) -> None:
        grip = env.site_pos()
        if self.phase == 0:
            if self._move(env, grip + [0, 0, self.hover], self.yaw0, 0.3) < 2e-3:
                self.phase = 1
        elif self.phase == 1:
            if self._move(env, grip - [0, 0, self.sink], self.yaw0, 0.12) < 1e-3:
                self.phase = 2
        else:
            q = env.q
            goal = env.fixture.goal + self.overshoot
            self.target_angle = min(
                self.target_angle + self.rate * env.control_dt, q + self.lead, goal
            )
            anchor, axis = self._hinge(env)
            target = _rotate_about(grip - [0, 0, self.sink], anchor, axis, self.target_angle - q)
            yaw = self.yaw0 + axis[2] * self.target_angle
            self._move(env, target, yaw, 0.3)
