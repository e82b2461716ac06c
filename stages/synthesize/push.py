"""One push in MuJoCo: settle a push-mode contact configuration, move the wrist, check stability.

The wrist targets are open-loop (a straight planar line at constant speed), so the dynamics run
in MuJoCo's C rollout (``mujoco.rollout``) in a few segments; between segments, and at every
recorded frame, the stored states are checked for the acceptance criteria. A failing push stops
at the end of the segment in which it failed, so rejected directions cost little simulation.
"""

from __future__ import annotations

from typing import NamedTuple

import mujoco
import mujoco.rollout
import numpy as np

from stages.ik.hand import wrist_from_pose, wrist_pose
from stages.relocation.contact import (
    ContactConfig,
    planar_yaw,
    push_direction,
    quat_to_mat,
    rest_up,
    tilt_cos,
)
from stages.sim.scene import Scene
from stages.synthesize.config import SynthesizeConfig

__all__ = ["ContactConfig", "PushResult", "PushSimulator", "planar_yaw", "push_direction"]

_STATE = mujoco.mjtState.mjSTATE_FULLPHYSICS


class PushResult(NamedTuple):
    """Outcome of one push attempt.

    Attributes:
        accepted: whether every acceptance check held over the whole travel.
        reason: "accepted" or why it failed (lost_contact, slip, tipped, left_behind,
            unstable, no_contact).
        direction: planar unit push direction (world).  # (2,)
        steps: physics steps simulated.
        frames: per recorded frame (T of them): ``time`` (T,), ``hand_q`` (T, n_action) in
            action coordinates, ``object_pose`` (T, 7), ``pad_pos`` (T, F, 3) world,
            ``tip_contact`` (T, F) bool, ``wrist_target`` (T, 2); only for accepted pushes.
        yaw: the commanded wrist yaw over the push [rad].
    """

    accepted: bool
    reason: str
    direction: np.ndarray
    steps: int
    frames: dict | None
    yaw: float = 0.0  # commanded wrist yaw over the push [rad]


class PushSimulator:
    """Simulates pushes in one scene (one object on the table).

    Args:
        scene: the tabletop scene with the object.
        cfg: synthesize parameters.
    """

    def __init__(self, scene: Scene, cfg: SynthesizeConfig):
        self.scene, self.cfg = scene, cfg
        m = scene.model
        self.model = m
        self.data = mujoco.MjData(m)
        self.check = mujoco.MjData(m)
        self.dt = float(m.opt.timestep)
        self.n_settle = int(round(cfg.settle_time / self.dt))
        self.n_push = max(1, int(round(cfg.distance / cfg.speed / self.dt)))
        self.frame_every = max(1, int(round(1.0 / (cfg.fps * self.dt))))
        self.object_geoms = np.flatnonzero(m.geom_bodyid == scene.object_body_id)
        self.geom_finger = np.full(m.ngeom, -1, dtype=np.int64)
        for f, body in enumerate(scene.tip_body_ids):
            self.geom_finger[m.geom_bodyid == body] = f
        self.is_object = np.zeros(m.ngeom, bool)
        self.is_object[self.object_geoms] = True
        self.n_fingers = len(scene.tip_body_ids)
        self.wrist_x = int(scene.actuator_ids[0])  # actions 0, 1: wrist translation x, y
        self.wrist_y = int(scene.actuator_ids[1])
        self.qadr = np.concatenate([scene.wrist_qpos_adr, scene.finger_qpos_adr])
        oq = scene.object_qpos_adr
        self.obj_adr = np.arange(oq, oq + 7)

    # -- state helpers -------------------------------------------------------------------------
    def _start(self, cfg: ContactConfig) -> np.ndarray:
        s = self.scene
        s.reset(self.data, q=cfg.hand_q[6:], wrist=cfg.hand_q[:6], object_pose=cfg.object_pose)
        return self.data.ctrl.copy()

    def tip_contacts(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """Per finger: touching the object, and the deepest penetration [m] (>= 0).  # (F,), (F,)"""
        n = data.ncon
        touching = np.zeros(self.n_fingers, bool)
        depth = np.zeros(self.n_fingers)
        if n == 0:
            return touching, depth
        geom = data.contact.geom[:n]
        dist = data.contact.dist[:n]
        for a, b in ((0, 1), (1, 0)):
            f = self.geom_finger[geom[:, a]]
            sel = (f >= 0) & self.is_object[geom[:, b]]
            if sel.any():
                np.maximum.at(depth, f[sel], np.maximum(0.0, -dist[sel]))
                ok = sel & (dist <= self.cfg.contact_tolerance)
                touching[f[ok]] = True
        return touching, depth

    def _frame(self, state: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        d = self.check
        mujoco.mj_setState(self.model, d, state, _STATE)
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_collision(self.model, d)
        touching, _ = self.tip_contacts(d)
        return (
            d.qpos[self.qadr].copy(),
            d.qpos[self.obj_adr].copy(),
            d.site_xpos[self.scene.pad_site_ids].copy(),
            touching,
        )

    # -- the push --------------------------------------------------------------------------------
    def controls(
        self,
        ctrl0: np.ndarray,
        direction: np.ndarray,
        yaw: float = 0.0,
        start: ContactConfig | None = None,
    ) -> np.ndarray:
        """Open-loop controls for settle + push.  # (n_settle + n_push, nu)

        Args:
            ctrl0: controls holding the start configuration.  # (nu,)
            direction: planar push direction (world).  # (2,)
            yaw: wrist rotation about the object's vertical axis over the push [rad].
            start: the start configuration (needed when ``yaw`` is not 0).
        """
        cfg = self.cfg
        n = self.n_settle + self.n_push
        ctrl = np.repeat(ctrl0[None], n, axis=0)
        offset = np.empty(n)
        ramp = np.arange(1, self.n_settle + 1) / max(1, self.n_settle)
        progress = np.zeros(n)
        progress[self.n_settle :] = np.arange(1, self.n_push + 1) / self.n_push
        offset[: self.n_settle] = cfg.press_depth * ramp
        offset[self.n_settle :] = cfg.press_depth + cfg.distance * progress[self.n_settle :]
        if yaw == 0.0:
            ctrl[:, self.wrist_x] += offset * direction[0]
            ctrl[:, self.wrist_y] += offset * direction[1]
            return ctrl
        wrist0 = np.asarray(start.hand_q[:6], dtype=np.float64)
        rot0, pos0 = wrist_pose(self.scene, wrist0[None])
        pivot0 = np.asarray(start.object_pose[:3], dtype=np.float64)
        angle = yaw * progress  # (n,)
        c, s = np.cos(angle), np.sin(angle)
        rz = np.zeros((n, 3, 3))
        rz[:, 0, 0], rz[:, 0, 1], rz[:, 1, 0], rz[:, 1, 1], rz[:, 2, 2] = c, -s, s, c, 1.0
        shift = np.zeros((n, 3))
        shift[:, :2] = offset[:, None] * direction[None, :]
        pos = pivot0 + shift + rz @ (pos0[0] - pivot0)
        joints = wrist_from_pose(self.scene, rz @ rot0[0], pos)  # (n, 6)
        joints[:, 3:] = np.unwrap(np.vstack([wrist0[3:], joints[:, 3:]]), axis=0)[1:]
        wrist_act = self.scene.actuator_ids[:6]
        ctrl[:, wrist_act] = joints + (ctrl0[wrist_act] - wrist0)
        return ctrl

    def simulate(self, cfg: ContactConfig, direction: np.ndarray, yaw: float = 0.0) -> PushResult:
        """Runs one push of ``cfg`` along ``direction`` turning by ``yaw`` [rad]; checks it at
        every recorded frame."""
        c = self.cfg
        ctrl0 = self._start(cfg)
        contacting = np.asarray(cfg.in_contact, bool)
        ctrl = self.controls(ctrl0, direction, yaw, cfg)
        state = np.empty(mujoco.mj_stateSize(self.model, _STATE))
        mujoco.mj_getState(self.model, self.data, state, _STATE)
        bounds = np.linspace(0, len(ctrl), c.segments + 1).round().astype(int)
        frames = {
            "time": [],
            "hand_q": [],
            "object_pose": [],
            "pad_pos": [],
            "tip_contact": [],
            "wrist_target": [],
        }
        steps = 0
        ref = None  # (object pose, pad positions in the object frame) at the push start
        up0 = rest_up(cfg.object_pose[3:])
        for a, b in zip(bounds[:-1], bounds[1:], strict=True):
            if b <= a:
                continue
            states, _ = mujoco.rollout.rollout(self.model, self.data, state[None], ctrl[None, a:b])
            states = states[0]
            steps += b - a
            state = states[-1]
            if not np.all(np.isfinite(state)):
                return PushResult(False, "unstable", direction, steps, None, yaw)
            for k in range(a, b):
                t_rel = k + 1 - self.n_settle  # steps since the push began
                if t_rel < 0 or t_rel % self.frame_every:
                    continue
                hq, obj, pads, touching = self._frame(states[k - a])
                rot = quat_to_mat(obj[3:])
                if np.degrees(np.arccos(np.clip(tilt_cos(rot, up0), -1, 1))) > c.max_tilt:
                    return PushResult(False, "tipped", direction, steps, None, yaw)
                if not touching[contacting].all():
                    reason = "no_contact" if ref is None else "lost_contact"
                    return PushResult(False, reason, direction, steps, None, yaw)
                local = (pads - obj[:3]) @ rot  # pads in the object frame
                if ref is None:
                    ref = (obj.copy(), local)
                drift = np.linalg.norm(local - ref[1], axis=1)[contacting]
                if drift.size and drift.max() > c.slip_tolerance:
                    return PushResult(False, "slip", direction, steps, None, yaw)
                frames["time"].append(t_rel * self.dt)
                frames["hand_q"].append(hq)
                frames["object_pose"].append(obj)
                frames["pad_pos"].append(pads)
                frames["tip_contact"].append(touching)
                frames["wrist_target"].append(ctrl[k, [self.wrist_x, self.wrist_y]])
        travelled = (frames["object_pose"][-1][:2] - ref[0][:2]) @ direction
        if travelled < c.min_follow * c.distance:
            return PushResult(False, "left_behind", direction, steps, None, yaw)
        out = {k: np.asarray(v) for k, v in frames.items()}
        return PushResult(True, "accepted", direction, steps, out, yaw)
