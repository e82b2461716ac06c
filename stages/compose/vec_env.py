"""N composite environments of one (Task A, Task B) pair stepped together (issue 28).

API (what the ppo and comp helpers call):

- :func:`load_pair` -> :class:`PairWorld`: everything one pair needs, read through the
  upstream stages' public readers: the composite scene (:mod:`stages.compose.scene`), the
  Task-A skill's held states (``held_source`` "policy": :mod:`stages.held_policy.reader`,
  "ik": :mod:`stages.held_states.reader`; follow ``release.held_source``), the pair's mask
  (:func:`stages.release.reader.load_pair_mask`) and both frozen base policies
  (:func:`stages.primitives.reader.load_base_policy`).
- :class:`CompositeVecEnv`: a pool of ``num_envs`` (``MjModel`` copy, ``MjData``) pairs, one per
  environment (the model copy carries that environment's fixture pose), stepped one control
  step (``control_dt / timestep`` physics steps, ``mj_step(..., nstep)``) at a time per listed
  environment. It knows the pair's ownership (``m_a``, ``m_b``: action masks; ``preserved``,
  ``released``: finger-joint indices), restores held states exactly
  (:meth:`CompositeVecEnv.restore`), writes actions (:meth:`apply`, clipped into the action
  range), judges retention (:meth:`offsets`, :meth:`retained`) and builds the scripted
  transition (:meth:`transition_action`).
- The residual environments (the :class:`~stages.compose.protocol.ResidualEnv` s the learner
  trains) are :mod:`stages.compose.residual_envs`; the runtime composition is
  :mod:`stages.compose.runtime`.

Why a pool of ``MjData`` and not ``mujoco.rollout``: rollout steps open-loop control sequences
from initial states and returns states, but does not hand back the solver warm start, so a
closed loop of one-control-step rollouts (the policies act every 20 ms) would restart every
step from a cold warm start and no longer reproduce the skill scene's steps bit for bit; and it
copies the full state out every physics step. The pool steps in place; a second worker is a
second process (benchmarks/compose_env.py measures both).

Threads: the base policies run on torch; a worker that steps these environments should call
``torch.set_num_threads(1)`` (the primitives config's ``threads``; :func:`~stages.compose.
runtime.run_composite` does): torch's default thread pool on a loaded 2-core machine made one
batched step 10x slower in a measurement.

Retention: the object is retained while its palm-frame position stays within
``retain_translation`` (0.05 m, the release trials' threshold) of its palm-frame position at
the held state.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import mujoco
import numpy as np

from stages.compose.scene import CompositeScene, composite_scene, fixture_of
from stages.compose.terms import held_displacement, held_offsets, palm_offset
from stages.held.skills import get_skill
from stages.held.states import FingerprintMismatch, HeldStateLibrary, mismatch_message
from stages.held_policy.reader import load_policy_held_states
from stages.held_states.reader import load_held_states
from stages.primitives.reader import START_WRIST, FlowSkillPolicy, SkillError, load_base_policy
from stages.release.reader import PairMask, expand_mask, load_pair_mask, parse_mask

__all__ = [
    "RETAIN_TRANSLATION",
    "CompositeVecEnv",
    "PairWorld",
    "load_pair",
    "smoothstep",
]

RETAIN_TRANSLATION = 0.05
"""Retained: the object stays this close to its held palm-frame position [m]."""


class PairWorld(NamedTuple):
    """One task pair's inputs.

    Attributes:
        task_a, task_b: the skills.
        scene: the composite scene.
        library: the Task-A skill's held states.
        mask: the pair's chosen mask (release stage).
        policy_a, policy_b: the frozen base policies.
        scene_cfg: the contacts stage's scene config.
        object_dir: the Task-A object's decompose directory.
    """

    task_a: str
    task_b: str
    scene: CompositeScene
    library: HeldStateLibrary
    mask: PairMask
    policy_a: FlowSkillPolicy | None
    policy_b: FlowSkillPolicy | None
    scene_cfg: Any
    object_dir: str


def load_pair(
    task_a: str,
    task_b: str,
    *,
    scene_cfg,
    object_dirs: Mapping[str, Path],
    held_dirs: Sequence[Path],
    held_source: str,
    release_gathered: Path,
    primitives_dirs: Sequence[Path] | None,
) -> PairWorld:
    """Read one pair's inputs (``primitives_dirs`` None: no base policies, for residual
    environments that need none, e.g. the stabilizer's).

    Raises:
        SkillError: unknown skill or no base policy of it; LibraryError: no held states,
            or ones of another model (FingerprintMismatch); MaskFileError: a bad mask file.
    """
    skill = get_skill(task_a)  # unknown Task A: one line
    fixture_of(task_b)  # unknown Task B: one line
    if held_source not in ("policy", "ik"):
        raise SkillError(f"held_source must be 'policy' or 'ik', got {held_source!r}")
    load = load_policy_held_states if held_source == "policy" else load_held_states
    lib = load([Path(d) for d in held_dirs], task_a)
    if lib.object_id not in object_dirs:
        raise SkillError(
            f"{task_a}: object {lib.object_id!r} of its held states is not in the decompose "
            f"artifact (it has {sorted(object_dirs)})"
        )
    object_dir = str(object_dirs[lib.object_id])
    cs = composite_scene(scene_cfg, str(Path(object_dir) / "object.xml"), task_b)
    if lib.fingerprint != cs.skill_print:
        raise FingerprintMismatch(mismatch_message(task_a, lib.parts, cs.skill_scene.model))
    mask = load_pair_mask(Path(release_gathered), task_a, task_b, cs.scene.hand)
    pa = pb = None
    if primitives_dirs is not None:
        pa = load_base_policy([Path(d) for d in primitives_dirs], skill.name)
        pb = load_base_policy([Path(d) for d in primitives_dirs], task_b)
    return PairWorld(task_a, task_b, cs, lib, mask, pa, pb, scene_cfg, object_dir)


def smoothstep(x: float) -> float:
    """``3x² - 2x³`` on [0, 1] (zero slope at both ends)."""
    x = min(max(float(x), 0.0), 1.0)
    return x * x * (3.0 - 2.0 * x)


class CompositeVecEnv:
    """A pool of composite environments of one pair (module docstring).

    Args:
        world: the pair.
        num_envs: environments.
        control_dt: seconds per control step (a multiple of the timestep).
        finger_mask: a finger mask overriding the pair's ("11111" for −Finger); None: the
            pair's.
    """

    def __init__(
        self,
        world: PairWorld,
        num_envs: int,
        control_dt: float = 0.02,
        finger_mask: str | None = None,
    ):
        if num_envs < 1:
            raise SkillError(f"num_envs must be >= 1, got {num_envs}")
        self.world, self.cs = world, world.scene
        self.num_envs = int(num_envs)
        self.models = [self.cs.model_copy() for _ in range(self.num_envs)]
        self.datas = [mujoco.MjData(m) for m in self.models]
        dt = self.cs.model.opt.timestep
        n_sub = control_dt / dt
        if control_dt <= 0 or abs(n_sub - round(n_sub)) > 1e-6:
            raise SkillError(f"control_dt must be a positive multiple of {dt} s, got {control_dt}")
        self.n_sub, self.control_dt = int(round(n_sub)), float(control_dt)
        hand = self.cs.scene.hand
        if finger_mask:
            am = expand_mask(hand, parse_mask(finger_mask, len(hand.fingers)))
            self.m_a, self.m_b, self.finger_mask = am.task_a, am.task_b, finger_mask
        else:
            self.m_a, self.m_b = world.mask.task_a_action, world.mask.task_b_action
            self.finger_mask = world.mask.mask
        self.preserved = np.flatnonzero(self.m_a[6:])
        self.released = np.flatnonzero(self.m_b[6:])
        self.lo, self.hi = self.cs.lo, self.cs.hi
        self.open_q = hand.pose_vector("open")
        n_action = hand.n_action
        self.q_hold = np.zeros((self.num_envs, n_action))
        self.held_pos = np.zeros((self.num_envs, 3))
        self.held_quat = np.tile([1.0, 0.0, 0.0, 0.0], (self.num_envs, 1))
        self.held_index = np.full(self.num_envs, -1)
        self.held_time = np.zeros(self.num_envs)
        self.transition_from = np.zeros((self.num_envs, n_action))
        weight = float(self.cs.model.body_subtreemass[self.cs.scene.object_body_id])
        self.object_weight = weight * float(np.linalg.norm(self.cs.model.opt.gravity))

    # ---- states ---------------------------------------------------------------------------

    def restore(self, i: int, k: int) -> None:
        """Environment ``i`` from held state ``k`` of the library (exact), fixture parked;
        its ``q_hold`` is the state's reference and its held pose the object's now."""
        lib = self.world.library
        self.cs.restore_held(self.models[i], self.datas[i], lib.state[k], lib.fingerprint)
        self.mark_held(i, np.clip(lib.reference[k], self.lo, self.hi))
        self.held_index[i] = k

    def mark_held(self, i: int, q_hold: np.ndarray) -> None:
        """Environment ``i`` is held now: store ``q_hold`` and the object's palm-frame pose."""
        self.q_hold[i] = q_hold
        self.held_pos[i], self.held_quat[i] = palm_offset(self.cs, self.datas[i])
        self.held_time[i] = self.datas[i].time

    def place_fixture(self, i: int, pose) -> None:
        self.cs.place_fixture(self.models[i], self.datas[i], pose)

    # ---- stepping -------------------------------------------------------------------------

    def apply(self, rows: Sequence[int], actions: np.ndarray) -> None:
        """Write actions (clipped into the action range) into the listed environments' ctrl.

        Args:
            rows: environment indices.
            actions: one 28-D action per row.  # (len(rows), n_action)
        """
        ctrl = self.cs.scene.action_ctrl(np.clip(actions, self.lo, self.hi))
        ids = self.cs.scene.actuator_ids
        for k, i in enumerate(rows):
            self.datas[i].ctrl[ids] = ctrl[k]

    def step(self, rows: Sequence[int]) -> None:
        """One control step of the listed environments."""
        for i in rows:
            mujoco.mj_step(self.models[i], self.datas[i], nstep=self.n_sub)

    def push(self, i: int, force: np.ndarray) -> None:
        """An external force on environment ``i``'s object (world frame) [N]."""
        self.datas[i].xfrc_applied[self.cs.scene.object_body_id, :3] = force

    # ---- judgement ------------------------------------------------------------------------

    def offsets(self, i: int) -> tuple[float, float]:
        """(displacement [m], rotation [rad]) of env ``i``'s object from its held pose in
        the palm frame."""
        return held_offsets(self.cs, self.datas[i], self.held_pos[i], self.held_quat[i])

    def displacement(self, i: int) -> float:
        """``offsets(i)[0]`` alone (no orientation computed) [m]."""
        return held_displacement(self.cs, self.datas[i], self.held_pos[i])

    def retained(self, i: int) -> bool:
        return bool(np.isfinite(self.datas[i].qpos).all()) and (
            self.displacement(i) < RETAIN_TRANSLATION
        )

    def fixture_progress(self, i: int) -> float:
        return self.cs.fixture.progress_at(float(self.datas[i].qpos[self.cs.fixture_qadr]))

    def fixture_success(self, i: int) -> bool:
        return float(self.datas[i].qpos[self.cs.fixture_qadr]) >= self.cs.fixture.goal

    # ---- transition -----------------------------------------------------------------------

    def begin_transition(self, i: int) -> None:
        """Remember where env ``i``'s transition starts: the wrist where it is, the fingers'
        held targets."""
        d = self.datas[i]
        start = self.q_hold[i].copy()
        start[:6] = d.qpos[self.cs.scene.wrist_qpos_adr]
        self.transition_from[i] = start

    def transition_action(self, i: int, frac: float, masked: bool = True) -> np.ndarray:
        """The scripted transition's action at fraction ``frac`` (0..1, smoothstep): the
        wrist from where it was toward Task B's start wrist (:data:`START_WRIST`), the
        released fingers (``masked``; none otherwise) from ``q_hold`` toward the open pose
        Task B starts from; the preserved fingers at ``q_hold``.  # (n_action,)"""
        s = smoothstep(frac)
        a = self.q_hold[i].copy()
        a[:6] = (1 - s) * self.transition_from[i, :6] + s * START_WRIST
        if masked:
            r = 6 + self.released
            a[r] = (1 - s) * self.q_hold[i, r] + s * self.open_q[self.released]
        return a
