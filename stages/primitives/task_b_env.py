"""The Task-B skill environment: dexforge's hand and one fixture on the table (issue 27).

:class:`FixtureEnv` builds the scene once (hand, table, the fixture attached under ``fixture/``)
and moves the fixture's fixed root body between episodes (``model.body_pos``/``body_quat`` of
its root, then ``mj_forward``), so an episode is a pure function of the ``rng`` it is reset
with. The hand starts free above the table, open, at :data:`START_WRIST` shifted by a uniform
offset of up to ``start_jitter`` per axis (drawn after the fixture pose). With :attr:`FixtureEnv.
locked` set (a :class:`~stages.primitives.locking.FingerLock`), the locked fingers start at, and
are driven to, their locked targets whatever the action says (:mod:`stages.primitives.locking`).

Observation (33 numbers for dexforge's hand; the seed's 32-37): the 6 wrist joint values
(tx, ty, tz [m], rx, ry, rz [rad]), the 22 finger joint angles [rad], the fixture's action
site (grip or press point) relative to the palm in world axes [m] (3), and the fixture joint's
coordinate and velocity (2).
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from stages.primitives.fixtures import FixtureSpec, PoseRange, fixture_spec
from stages.primitives.locking import FingerLock
from stages.primitives.recording import FixtureRecorder
from stages.primitives.skill import SkillEnv, SkillError
from stages.sim.fixture_mjcf import fixture_prefix
from stages.sim.hand_spec import load_hand_spec
from stages.sim.scene import SceneError, SimParams, TableParams, build_scene

__all__ = ["START_WRIST", "FixtureEnv", "REACH_MARGIN"]

START_WRIST = np.array([-0.1, 0.0, 0.08, 0.0, 0.0, 0.0])
"""Wrist joint values at reset: 10 cm behind and 8 cm above the scene's zero-action pose."""

REACH_MARGIN = 0.05
"""Slack kept inside each wrist slide's range when checking that a fixture is reachable [m]."""

_FINGER_REACH = 0.19  # wrist origin to the fingertips along the fingers at the open pose [m]


def _yaw_quat(yaw: float) -> np.ndarray:
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


class FixtureEnv(SkillEnv):
    """Hand + one Task-B fixture.

    Args:
        name: skill name (``"OpenDoor"``, ...).
        fixture: fixture name (a key of :data:`stages.primitives.fixtures.FIXTURES`).
        scene_cfg: the scene settings (``hand``, ``table``, ``sim`` with ``params()``, e.g. the
            contacts config's ``scene``), or None for dexforge_right on the default table.
        poses: per-episode pose ranges of the fixture (a PoseRange, a mapping ``{x, y, yaw}`` or
            three (low, high) pairs); the fixture's defaults if None.
        control_dt: seconds per action (a multiple of the timestep) [s].
        max_steps: control steps per episode.
        start_jitter: half-width of the uniform offset of the hand's start translation [m].

    Raises:
        SkillError: unknown fixture, a pose range off the table or out of the hand's reach,
            bad control settings.
    """

    task = "B"

    def __init__(
        self,
        name: str,
        fixture: str,
        scene_cfg: Any = None,
        poses: PoseRange | Mapping | Sequence | None = None,
        control_dt: float = 0.02,
        max_steps: int = 300,
        start_jitter: float = 0.03,
    ):
        self.name = name
        self.fixture: FixtureSpec = fixture_spec(fixture)
        self.poses = PoseRange.of(self.fixture.poses if poses is None else poses, name)
        if scene_cfg is None:
            hand, table, sim = load_hand_spec("dexforge_right"), TableParams(), SimParams()
        else:
            hand, table, sim = (
                load_hand_spec(scene_cfg.hand),
                scene_cfg.table.params(),
                scene_cfg.sim.params(),
            )
        n_sub = control_dt / sim.timestep
        if control_dt <= 0 or abs(n_sub - round(n_sub)) > 1e-6:
            raise SkillError(
                f"{name}: control_dt must be a positive multiple of the timestep "
                f"{sim.timestep} s, got {control_dt}"
            )
        if max_steps < 1:
            raise SkillError(f"{name}: max_steps must be >= 1, got {max_steps}")
        self.control_dt, self.max_steps, self._n_sub = (
            float(control_dt),
            int(max_steps),
            int(round(n_sub)),
        )
        if not 0 <= start_jitter <= 0.05:
            raise SkillError(f"{name}: start_jitter must be in [0, 0.05] m, got {start_jitter}")
        self.start_jitter = float(start_jitter)
        self._table = table
        # compiled with the fixture parked 5 m above the table (where it touches nothing):
        # every episode places it, and _check_reach checks its range against the start pose
        parked = (0.0, 0.0, 5.0)
        try:
            self.scene = build_scene(
                hand, None, table, sim, goal=False, fixtures=[(self.fixture.mjcf, parked)]
            )
        except SceneError as exc:
            raise SkillError(f"{name}: {exc}") from None
        self.data = mujoco.MjData(self.scene.model)
        self._qadr, self._dadr, self._site = self.fixture.ids(self.scene.model)
        self._root = int(self.scene.fixture_body_ids[0])
        self.on_substep = None  # called with data after every simulation step (a recorder)
        self.locked: FingerLock | None = None  # fingers held curled from the next reset on
        self._check_reach()
        self._start(np.array([np.mean(self.poses.x), np.mean(self.poses.y), 0.0]))
        self.t = 0

    # ---- placement ------------------------------------------------------------------------

    def _pose7(self, pose: np.ndarray) -> np.ndarray:
        return np.concatenate([[pose[0], pose[1], self._table.height], _yaw_quat(pose[2])])

    def place(self, pose: np.ndarray) -> None:
        """Move the fixture to ``pose`` = (x [m], y [m], yaw [rad]) on the table top."""
        p7 = self._pose7(np.asarray(pose, dtype=np.float64))
        self.scene.model.body_pos[self._root] = p7[:3]
        self.scene.model.body_quat[self._root] = p7[3:]
        self.pose = np.asarray(pose, dtype=np.float64).copy()
        mujoco.mj_forward(self.scene.model, self.data)

    def _check_reach(self) -> None:
        """Every corner of the pose ranges must keep the fixture on the table, clear of the hand
        at its start pose, and its action site inside the wrist's reach."""
        m = self.scene.model
        slides = m.dof_jntid[self.scene.wrist_dof_adr[:3]]
        lo, hi = m.jnt_range[slides, 0] + REACH_MARGIN, m.jnt_range[slides, 1] - REACH_MARGIN
        half = np.asarray(self._table.size) / 2
        names = [m.geom(g).name for g in range(m.ngeom)]
        fixture_geom = np.array([n.startswith(fixture_prefix(0)) for n in names])
        for corner in self.poses.corners():
            where = f"{self.name}: fixture pose {np.round(corner, 3).tolist()}"
            if np.any(np.abs(corner[:2]) > half):
                raise SkillError(f"{where} is off the table (|x|, |y| <= {half.tolist()} m)")
            for shift in self.start_jitter * np.array(list(itertools.product((-1, 1), repeat=3))):
                self._start(corner, shift)
                for c in self.data.contact[: self.data.ncon]:
                    if c.dist < 0 and fixture_geom[c.geom1] != fixture_geom[c.geom2]:
                        raise SkillError(
                            f"{where} overlaps the hand's start pose ({names[c.geom1]!r} "
                            f"touches {names[c.geom2]!r})"
                        )
            need = self.data.site_xpos[self._site] - self.scene.hand_pos - [_FINGER_REACH, 0, 0]
            if np.any(need < lo) or np.any(need > hi):
                raise SkillError(
                    f"{where} puts its {self.fixture.site} site out of the hand's reach (wrist "
                    f"translation {np.round(need, 3).tolist()} m outside "
                    f"[{lo.round(3).tolist()}, {hi.round(3).tolist()}])"
                )

    def _start(self, pose: np.ndarray, shift: np.ndarray | None = None) -> None:
        """The episode start: hand open at :data:`START_WRIST` (its translation plus ``shift``
        [m]), fixture at rest at ``pose``."""
        wrist = START_WRIST.copy()
        if shift is not None:
            wrist[:3] += shift
        self.scene.reset(self.data, wrist=wrist)
        self.data.qpos[self._qadr] = self.fixture.reset_q
        self.place(pose)

    # ---- episode --------------------------------------------------------------------------

    @property
    def obs_dim(self) -> int:
        return 6 + len(self.scene.finger_qpos_adr) + 5

    def reset(self, rng: np.random.Generator) -> np.ndarray:
        pose = self.poses.sample(rng)
        shift = self.start_jitter * (2 * rng.random(3) - 1)
        self._start(pose, shift)
        if self.locked is not None:
            self.data.qpos[self.scene.finger_qpos_adr[self.locked.index]] = self.locked.q
            mujoco.mj_forward(self.scene.model, self.data)
        self.t = 0
        return self.observation()

    def step(self, action: np.ndarray) -> np.ndarray:
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (self.action_dim,):
            raise SkillError(
                f"{self.name}: action must have shape ({self.action_dim},), got {action.shape}"
            )
        if self.locked is not None:
            action = action.copy()
            action[6 + self.locked.index] = self.locked.q
        self.scene.set_action(self.data, action)
        if self.on_substep is None:
            mujoco.mj_step(self.scene.model, self.data, nstep=self._n_sub)
        else:
            for _ in range(self._n_sub):
                mujoco.mj_step(self.scene.model, self.data)
                self.on_substep(self.data)
        self.t += 1
        return self.observation()

    def recorder(self, path: Path, metadata: Mapping[str, str]) -> FixtureRecorder:
        """An MCAP recorder of this environment's episodes (set it as ``on_substep``)."""
        return FixtureRecorder(path, self.scene, lambda: (self.q, self.progress()), metadata)

    def observation(self) -> np.ndarray:
        d, s = self.data, self.scene
        rel = d.site_xpos[self._site] - d.xpos[s.palm_body_id]
        return np.concatenate(
            [
                d.qpos[s.wrist_qpos_adr],
                d.qpos[s.finger_qpos_adr],
                rel,
                [d.qpos[self._qadr], d.qvel[self._dadr]],
            ]
        )

    @property
    def q(self) -> float:
        """The fixture joint's coordinate."""
        return float(self.data.qpos[self._qadr])

    def site_pos(self) -> np.ndarray:
        """World position of the fixture's action site [m].  # (3,)"""
        return self.data.site_xpos[self._site].copy()

    def progress(self) -> float:
        return self.fixture.progress_at(self.q)

    def success(self) -> bool:
        return self.q >= self.fixture.goal

    def done(self) -> bool:
        """Success, a timeout, or a diverged simulation."""
        return self.success() or self.t >= self.max_steps or self.unstable()

    def unstable(self) -> bool:
        return bool(
            not np.all(np.isfinite(self.data.qpos))
            or self.data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number
        )

    def failure_reason(self) -> str:
        if not self.success() and self.unstable():
            return "unstable"
        return self.fixture.failure_at(self.q)
