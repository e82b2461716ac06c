"""Hand IK problems and wrist-pose conversions of a dexforge scene (shared by the stages).

The wrist of every dexforge scene is 3 world-axis slides from ``scene.hand_pos`` and 3 hinges
(intrinsic x-y-z), so a wrist pose (rotation ``R``, origin ``p``) maps to joint values
``(p - hand_pos, euler_xyz(R))`` (:func:`wrist_from_pose`, :func:`wrist_pose`).

Two IK problems, which differ on purpose (their targets and joints are not the same):

- :func:`ik_problem` (the contacts stage's sampling): built on the hand-only scene (the
  object's free joint would only be held fixed), one per set of contacting fingers, cached per
  process. Targets, in order: per contacting finger its pad-site origin (the pad centre) and an
  *alignment point* ``align_depth`` behind the pad (inside the finger, on the pad normal) whose
  target lies ``align_depth`` outside the surface along the outward normal, which turns the pad
  to face the surface. The wrist is regularised by the posture term toward each
  configuration's sampled wrist (the solvers' per-configuration ``posture_reference``), so only
  the pad targets need to reach their tolerance for a solve to converge.
- :func:`hand_ik_problem` (synthesize's labels, the relocation placement and pinch fits): every
  wrist and finger joint of a given scene, the pad sites of all fingers as targets, posture
  weights per wrist and finger joint (:class:`PostureWeights`), with the permutations between
  the problem's dof order and the action order (:class:`HandIK`).
"""

from __future__ import annotations

from functools import lru_cache
from typing import NamedTuple, Protocol

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from stages.ik import IKProblem, TipTarget
from stages.sim.hand_spec import MOUNT_WRIST_JOINTS, load_hand_spec
from stages.sim.scene import Scene, build_scene

__all__ = [
    "HandIK",
    "HandWeights",
    "PostureWeights",
    "hand_ik_problem",
    "hand_scene",
    "ik_problem",
    "wrist_from_pose",
    "wrist_pose",
]


@lru_cache(maxsize=8)
def hand_scene(hand: str) -> Scene:
    """The hand-only tabletop scene (no object, no goal) of a hand, cached per process."""
    return build_scene(load_hand_spec(hand), None, goal=False)


def wrist_from_pose(scene: Scene, rot: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """Wrist joint values of a wrist frame pose.

    Args:
        scene: the scene (its ``hand_pos`` is the slide origin).
        rot: wrist frame orientation in the world.  # (B, 3, 3)
        pos: wrist frame origin in the world [m].  # (B, 3)

    Returns:
        (tx, ty, tz [m], rx, ry, rz [rad]) per pose.  # (B, 6)
    """
    euler = Rotation.from_matrix(np.asarray(rot)).as_euler("XYZ")
    return np.concatenate([np.asarray(pos) - scene.hand_pos, euler], axis=-1)


def wrist_pose(scene: Scene, wrist: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Wrist frame orientation and origin of wrist joint values (inverse of the above).

    Args:
        scene: the scene.
        wrist: wrist joint values.  # (B, 6)

    Returns:
        Rotations (B, 3, 3) and origins (B, 3) [m].
    """
    wrist = np.asarray(wrist, dtype=np.float64)
    rot = Rotation.from_euler("XYZ", wrist[:, 3:]).as_matrix()
    return rot, wrist[:, :3] + scene.hand_pos


@lru_cache(maxsize=64)
def ik_problem(
    hand: str,
    fingers: tuple[int, ...],
    align_depth: float,
    align_weight: float,
    wrist_weight: float,
    wrist_rot_weight: float,
    finger_posture_weight: float,
    thumb_posture_weight: float | None = None,
) -> IKProblem:
    """The IK problem of one set of contacting fingers (cached per process).

    Args:
        hand: hand name.
        fingers: indices of the contacting fingers (sorted).
        align_depth: distance of the alignment point behind the pad [m].
        align_weight: weight of the alignment targets [1/m] (pad targets have weight 1).
        wrist_weight: posture weight of the wrist slides toward the sampled wrist [1/m].
        wrist_rot_weight: posture weight of the wrist hinges toward the sampled wrist [1/rad].
        finger_posture_weight: posture weight of the optimised finger joints toward the
            neutral pose [1/rad].
        thumb_posture_weight: the same for the thumb's joints (the spec's thumb); None:
            ``finger_posture_weight``.

    Returns:
        The problem; optimised joints: the 6 wrist joints and the contacting fingers' joints;
        targets: pad centre and alignment point per finger of ``fingers``; posture reference:
        wrist 0 (give each configuration its sampled wrist), fingers neutral.
    """
    scene = hand_scene(hand)
    spec, model = scene.hand, scene.model
    wrist_names = spec.wrist_joints or MOUNT_WRIST_JOINTS
    joints = list(wrist_names)
    for i in fingers:
        joints.extend(spec.fingers[i].joints)
    targets, weights = [], []
    for i in fingers:
        site = int(scene.pad_site_ids[i])
        targets.append(TipTarget("site", site))
        targets.append(TipTarget("site", site, np.array([0.0, 0.0, -align_depth])))
        weights.extend([1.0, align_weight])
    neutral = dict(zip(spec.finger_joints, spec.pose_vector("neutral"), strict=True))
    ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in joints]
    order = np.argsort(model.jnt_dofadr[ids], kind="stable")
    names = [joints[k] for k in order]
    reference = np.array([neutral.get(j, 0.0) for j in names])
    wrist_w = dict(zip(wrist_names, [wrist_weight] * 3 + [wrist_rot_weight] * 3, strict=True))
    finger_w = {j: finger_posture_weight for j in spec.finger_joints}
    if thumb_posture_weight is not None:
        finger_w.update({j: thumb_posture_weight for j in spec.fingers[spec.thumb_index].joints})
    posture = np.array([wrist_w.get(j, finger_w.get(j, finger_posture_weight)) for j in names])
    return IKProblem(
        model=model,
        qpos_indices=model.jnt_qposadr[np.asarray(ids)[order]],
        targets=tuple(targets),
        target_weights=np.asarray(weights),
        posture_weights=posture,
        posture_reference=reference,
    )


class PostureWeights(Protocol):
    """The posture weights of :func:`hand_ik_problem`: :class:`HandWeights` or any object with
    these two attributes (e.g. synthesize's config)."""

    @property
    def wrist_weight(self) -> float:
        """Posture weight of the wrist joints."""
        ...

    @property
    def finger_weight(self) -> float:
        """Posture weight of the finger joints."""
        ...


class HandWeights(NamedTuple):
    """Posture weights of :func:`hand_ik_problem` given as values."""

    wrist_weight: float
    finger_weight: float


class HandIK(NamedTuple):
    """The IK problem of a scene's hand and the permutations between its dof order and the
    action-coordinate order (wrist 6 + finger joints) of ``hand_q``."""

    problem: IKProblem
    qpos_order: np.ndarray  # action coordinate index of each problem dof
    action_order: np.ndarray  # problem dof index of each action coordinate


def hand_ik_problem(scene: Scene, cfg: PostureWeights) -> HandIK:
    """IK over wrist + finger joints with the pad sites as targets."""
    m = scene.model
    qadr = np.concatenate([scene.wrist_qpos_adr, scene.finger_qpos_adr])
    weights = np.full(len(qadr), cfg.finger_weight)
    weights[: len(scene.wrist_qpos_adr)] = cfg.wrist_weight
    targets = tuple(TipTarget("site", int(s)) for s in scene.pad_site_ids)
    order = np.argsort(qadr)  # the problem wants dof (qpos) order
    problem = IKProblem(
        model=m,
        qpos_indices=qadr[order],
        targets=targets,
        posture_weights=weights[order],
    )
    return HandIK(problem, order, np.argsort(order))
