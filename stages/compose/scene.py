"""The composite scene: a Task-A skill's object scene plus one Task-B fixture (issue 28).

API (what the compose and composite stages call):

- ``CompositeScene(scene_cfg, object_xml, task_b)`` builds the contacts stage's scene of the
  Task-A object (:func:`stages.held.scene.scene_tools`, the scene the held states belong to)
  again with the Task-B skill's fixture attached under ``fixture/`` exactly as
  :class:`stages.primitives.task_b_env.FixtureEnv` attaches it (``build_scene(...,
  fixtures=[(mjcf, PARKED)])``), parked :data:`PARKED` (5 m above the table, where it touches
  nothing).
- :meth:`CompositeScene.restore_held` restores a held state exactly: into the fixture-less skill
  scene first (:func:`stages.held.states.restore_state`, fingerprint-checked), then every
  joint's qpos/qvel/qacc_warmstart, every actuator's ctrl/act and the time are copied **by
  name** into the composite data; the fixture stands at its reset coordinate, parked. The hand
  and object state is then the stored one bit for bit, and stepping the composite scene with
  the fixture parked reproduces the skill scene's steps exactly (tests/stages/compose/
  test_scene.py; both models solve the same contacts, the fixture's own rows are decoupled).
- :meth:`CompositeScene.copy_from_skill` copies a live skill-scene data (a Task-A rollout that
  just became held) into composite data the same way.
- :meth:`CompositeScene.place_fixture` / :meth:`park_fixture` move the fixture's fixed root in a
  per-environment model copy (:meth:`model_copy`): per-env ``MjModel`` copies (0.6 MB each,
  ~1 ms to copy) cost nothing per step, while a mocap root would change the fixture's MJCF and
  its dynamics against FixtureEnv's; so the pose lives in ``model.body_pos``/``body_quat``.
- :func:`composite_scene` caches one per (scene config, object, Task B) per process.
"""

from __future__ import annotations

import copy
import functools
from pathlib import Path

import mujoco
import numpy as np

from stages.held.fingers import FingerMap
from stages.held.scene import scene_tools
from stages.held.states import restore_state
from stages.primitives.reader import SKILL_FIXTURES, FixtureSpec, SkillError, fixture_spec
from stages.sim.hand_spec import load_hand_spec
from stages.sim.scene import Scene, SceneError, build_scene

__all__ = [
    "PARKED",
    "TOUCH_FIXTURE",
    "TOUCH_TABLE",
    "CompositeScene",
    "composite_scene",
    "fixture_of",
    "touch_label",
]

PARKED = (0.0, 0.0, 5.0)
"""Where the fixture waits while Task A runs (FixtureEnv's compile-time position) [m]."""
TOUCH_FIXTURE, TOUCH_TABLE = 1, 2
"""Bit flags of :meth:`CompositeScene.object_touches`: the object touches the fixture, the table."""


def touch_label(flags: int) -> str:
    """``""``, ``"fixture"``, ``"table"`` or ``"fixture+table"`` for touch bit flags."""
    parts = [n for f, n in ((TOUCH_FIXTURE, "fixture"), (TOUCH_TABLE, "table")) if flags & f]
    return "+".join(parts)


def fixture_of(task_b: str) -> FixtureSpec:
    """The fixture spec of Task-B skill ``task_b``.

    Raises:
        SkillError: unknown Task-B skill (lists the valid ones).
    """
    if task_b not in SKILL_FIXTURES:
        raise SkillError(f"unknown Task-B skill {task_b!r}; valid: {', '.join(SKILL_FIXTURES)}")
    return fixture_spec(SKILL_FIXTURES[task_b][0])


def _yaw_quat(yaw: float) -> np.ndarray:
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


def _index_map(src: mujoco.MjModel, dst: mujoco.MjModel, objtype, n: int) -> np.ndarray:
    """For every named element of ``src`` (count ``n``), its id in ``dst`` by name."""
    out = np.empty(n, dtype=int)
    for i in range(n):
        name = mujoco.mj_id2name(src, objtype, i)
        j = mujoco.mj_name2id(dst, objtype, name) if name else -1
        if j < 0:
            raise SceneError(f"composite scene lacks the skill scene's {objtype.name} {name!r}")
        out[i] = j
    return out


class CompositeScene:
    """A Task-A object scene with one Task-B fixture (see the module docstring).

    Args:
        scene_cfg: the contacts stage's scene config (``hand``, ``table``, ``sim``).
        object_xml: the Task-A object's object.xml (decompose artifact).
        task_b: the Task-B skill whose fixture is attached.

    Attributes:
        skill_scene: the fixture-less skill scene the held states belong to (cached).
        skill_print: its model fingerprint.
        scene: the composite :class:`~stages.sim.scene.Scene`.
        fmap: the composite scene's finger map.
        fixture: the Task-B fixture spec.
        fixture_qadr, fixture_dadr, fixture_site: the fixture joint's qpos/dof address and its
            action site id.
        fixture_root: the fixture's root body id.
    """

    def __init__(self, scene_cfg, object_xml: str | Path, task_b: str):
        self.task_b = task_b
        self.fixture = fixture_of(task_b)
        self.object_xml = str(object_xml)
        self.skill_scene, self.skill_fmap, self.skill_print = scene_tools(
            scene_cfg, self.object_xml
        )
        hand = load_hand_spec(scene_cfg.hand)
        self.table = scene_cfg.table.params()
        self.scene: Scene = build_scene(
            hand,
            Path(self.object_xml),
            self.table,
            scene_cfg.sim.params(),
            goal=False,
            fixtures=[(self.fixture.mjcf, PARKED)],
        )
        self.model = self.scene.model
        self.fmap = FingerMap(self.scene)
        self.fixture_qadr, self.fixture_dadr, self.fixture_site = self.fixture.ids(self.model)
        self.fixture_root = int(self.scene.fixture_body_ids[0])
        self.fixture_geom = np.isin(
            self.model.geom_bodyid, self._fixture_bodies(self.model, self.fixture_root)
        )
        self.object_geom = self.model.geom_bodyid == self.scene.object_body_id
        self.table_geom = self.model.geom_bodyid == 0  # the world body's geoms: the table
        src, dst = self.skill_scene.model, self.model
        J, A = mujoco.mjtObj.mjOBJ_JOINT, mujoco.mjtObj.mjOBJ_ACTUATOR
        joints = _index_map(src, dst, J, src.njnt)
        qs, qd, vs, vd = [], [], [], []
        for i, j in enumerate(joints):
            nq = _width(src, i, qpos=True)
            nv = _width(src, i, qpos=False)
            qs += range(src.jnt_qposadr[i], src.jnt_qposadr[i] + nq)
            qd += range(dst.jnt_qposadr[j], dst.jnt_qposadr[j] + nq)
            vs += range(src.jnt_dofadr[i], src.jnt_dofadr[i] + nv)
            vd += range(dst.jnt_dofadr[j], dst.jnt_dofadr[j] + nv)
        self._q = (np.array(qs), np.array(qd))
        self._v = (np.array(vs), np.array(vd))
        acts = _index_map(src, dst, A, src.nu)
        self._u = (np.arange(src.nu), acts)
        a_src = [k for i in range(src.nu) for k in _act_range(src, i)]
        a_dst = [k for j in acts for k in _act_range(dst, j)]
        self._act = (np.array(a_src, dtype=int), np.array(a_dst, dtype=int))
        self._scratch = mujoco.MjData(src)
        self.lo, self.hi = self.scene.action_range()

    @staticmethod
    def _fixture_bodies(model: mujoco.MjModel, root: int) -> np.ndarray:
        return np.array([b for b in range(model.nbody) if _under(model, b, root)], dtype=int)

    # ---- models and data ------------------------------------------------------------------

    def model_copy(self) -> mujoco.MjModel:
        """A copy of the composite model (one per environment: its own fixture pose)."""
        return copy.copy(self.model)

    def new_data(self, model: mujoco.MjModel | None = None) -> mujoco.MjData:
        return mujoco.MjData(self.model if model is None else model)

    # ---- states ---------------------------------------------------------------------------

    def copy_from_skill(
        self, skill_data: mujoco.MjData, model: mujoco.MjModel, data: mujoco.MjData
    ) -> None:
        """Write a skill-scene state into composite ``data`` by name (the fixture parked at
        its reset coordinate, at rest), then ``mj_forward`` keeping the warm start."""
        self.park_fixture(model, data, forward=False)
        mujoco.mj_resetData(model, data)
        (qs, qd), (vs, vd) = self._q, self._v
        data.qpos[qd] = skill_data.qpos[qs]
        data.qvel[vd] = skill_data.qvel[vs]
        data.qacc_warmstart[vd] = skill_data.qacc_warmstart[vs]
        data.qfrc_applied[vd] = skill_data.qfrc_applied[vs]
        data.ctrl[self._u[1]] = skill_data.ctrl[self._u[0]]
        if len(self._act[0]):
            data.act[self._act[1]] = skill_data.act[self._act[0]]
        data.time = skill_data.time
        data.qpos[self.fixture_qadr] = self.fixture.reset_q
        warm = data.qacc_warmstart.copy()
        mujoco.mj_forward(model, data)
        data.qacc_warmstart[:] = warm

    def restore_held(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        state: np.ndarray,
        fingerprint: str | None,
    ) -> None:
        """Restore a held state (of the skill scene, fingerprint-checked) into composite data.

        Raises:
            FingerprintMismatch: the state belongs to another model than the skill scene.
        """
        restore_state(
            self.skill_scene.model, self._scratch, state, fingerprint, model_print=self.skill_print
        )
        self.copy_from_skill(self._scratch, model, data)

    # ---- fixture --------------------------------------------------------------------------

    def fixture_pose7(self, pose) -> np.ndarray:
        """World (pos, quat) of the fixture root for a table pose (x, y, yaw).  # (7,)"""
        pose = np.asarray(pose, dtype=np.float64)
        return np.concatenate([[pose[0], pose[1], self.table.height], _yaw_quat(pose[2])])

    def place_fixture(
        self, model: mujoco.MjModel, data: mujoco.MjData, pose, forward: bool = True
    ) -> None:
        """Stand the fixture on the table at ``pose`` = (x [m], y [m], yaw [rad]) in
        ``model`` (an environment's own copy), as :meth:`FixtureEnv.place` does."""
        p7 = self.fixture_pose7(pose)
        model.body_pos[self.fixture_root] = p7[:3]
        model.body_quat[self.fixture_root] = p7[3:]
        if forward:
            warm = data.qacc_warmstart.copy()
            mujoco.mj_forward(model, data)
            data.qacc_warmstart[:] = warm

    def park_fixture(self, model: mujoco.MjModel, data: mujoco.MjData, forward: bool = True):
        """Move the fixture back to :data:`PARKED` (identity orientation)."""
        model.body_pos[self.fixture_root] = PARKED
        model.body_quat[self.fixture_root] = (1.0, 0.0, 0.0, 0.0)
        if forward:
            warm = data.qacc_warmstart.copy()
            mujoco.mj_forward(model, data)
            data.qacc_warmstart[:] = warm

    def object_touches(self, data: mujoco.MjData) -> int:
        """What the object touches now besides the hand, as bit flags: :data:`TOUCH_FIXTURE`
        (any fixture geom), :data:`TOUCH_TABLE` (the table); 0 for neither."""
        n = data.ncon
        if not n:
            return 0
        g = data.contact.geom[:n]
        o = self.object_geom[g]
        one = o[:, 0] != o[:, 1]
        if not one.any():
            return 0
        other = np.where(o[:, 0], g[:, 1], g[:, 0])[one]
        fixture = TOUCH_FIXTURE if self.fixture_geom[other].any() else 0
        return fixture | (TOUCH_TABLE if self.table_geom[other].any() else 0)

    def fixture_touches(self, data: mujoco.MjData) -> list[tuple[str, str]]:
        """Pairs of geom names (fixture, other) in penetrating contact now."""
        m, out = self.model, []
        for c in data.contact[: data.ncon]:
            a, b = self.fixture_geom[c.geom1], self.fixture_geom[c.geom2]
            if c.dist < 0 and a != b:
                g_f, g_o = (c.geom1, c.geom2) if a else (c.geom2, c.geom1)
                out.append((m.geom(g_f).name, m.geom(g_o).name))
        return out


def _width(model: mujoco.MjModel, j: int, qpos: bool) -> int:
    t = model.jnt_type[j]
    if t == mujoco.mjtJoint.mjJNT_FREE:
        return 7 if qpos else 6
    if t == mujoco.mjtJoint.mjJNT_BALL:
        return 4 if qpos else 3
    return 1


def _act_range(model: mujoco.MjModel, i: int) -> range:
    adr = int(model.actuator_actadr[i])
    return range(adr, adr + int(model.actuator_actnum[i])) if adr >= 0 else range(0)


def _under(model: mujoco.MjModel, body: int, root: int) -> bool:
    while body > 0:
        if body == root:
            return True
        body = int(model.body_parentid[body])
    return False


@functools.lru_cache(maxsize=16)
def composite_scene(scene_cfg, object_xml: str, task_b: str) -> CompositeScene:
    """The composite scene of (scene config, Task-A object, Task B), cached per process."""
    return CompositeScene(scene_cfg, object_xml, task_b)
