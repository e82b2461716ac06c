"""The free-range sweep of a release trial's end state (the released joints' residual dexterity).

:func:`free_range` sweeps each released joint over ``FREE_RANGE_SAMPLES`` values of its range
(the rest of the hand as the trial ended), in kinematics, and counts the values at which that
finger does not penetrate the object or the table (see :mod:`stages.release.trials`).
"""

from __future__ import annotations

import copy
from typing import NamedTuple

import mujoco
import numpy as np

from stages.held_states.simulate import FingerMap
from stages.sim.scene import Scene

__all__ = ["FREE_RANGE_SAMPLES", "free_range", "scratch_data"]

FREE_RANGE_SAMPLES = 9
"""Values per released joint at which :func:`free_range` checks for contact."""


_SCRATCH: dict[int, tuple[mujoco.MjModel, mujoco.MjData]] = {}


def scratch_data(model: mujoco.MjModel) -> mujoco.MjData:
    """A scratch ``MjData`` of ``model``, made once per model and process (kinematics sweeps
    and pose targets overwrite the qpos they use, so its earlier contents do not matter)."""
    hit = _SCRATCH.get(id(model))
    if hit is None or hit[0] is not model:
        if len(_SCRATCH) >= 16:
            _SCRATCH.clear()
        hit = _SCRATCH[id(model)] = (model, mujoco.MjData(model))
    return hit[1]


def free_range(scene: Scene, fmap: FingerMap, data: mujoco.MjData, joints: np.ndarray) -> float:
    """Mean fraction of each joint's range over which its finger clears object and table.

    Args:
        scene: the scene.
        fmap: its finger map.
        data: the state to sweep from (not changed; a copy is swept).
        joints: finger-joint indices (spec.finger_joints order) to sweep.  # (K,)

    Returns:
        The mean over ``joints`` of the free share of ``FREE_RANGE_SAMPLES`` values spread
        evenly over the joint's range [0, 1].
    """
    tools = _sweep_tools(scene, fmap)
    adr = scene.finger_qpos_adr
    fracs = []
    current = -1
    for j in np.asarray(joints, dtype=int).tolist():
        finger = tools.owner[j]
        model, scratch = tools.finger_models[finger]
        if finger != current:
            scratch.qpos[:] = data.qpos
            current = finger
        free = 0
        for value in tools.samples[j]:
            scratch.qpos[adr[j]] = value
            mujoco.mj_kinematics(model, scratch)
            mujoco.mj_collision(model, scratch)
            free += not _finger_blocked(scratch, tools.geom_finger, tools.outside, finger)
        scratch.qpos[adr[j]] = data.qpos[adr[j]]
        fracs.append(free / FREE_RANGE_SAMPLES)
    return float(np.mean(fracs))


class _SweepTools(NamedTuple):
    """What :func:`free_range` needs of a scene, made once per scene and process.

    ``finger_models[f]``: a copy of the model in which only finger ``f``'s geoms, the object's
    and the table collide (every other geom has contype and conaffinity 0), with a scratch
    data. Kinematics are the same as the model's, and the contacts of finger ``f`` with the
    object and the table are the same pairs computed the same way, so the sweep's answer is
    the full model's; the collision pass only skips the pairs the answer does not read.
    """

    owner: dict[int, int]
    samples: dict[int, np.ndarray]
    outside: list
    geom_finger: list
    finger_models: list


_SWEEP: dict[int, tuple[mujoco.MjModel, _SweepTools]] = {}


def _sweep_tools(scene: Scene, fmap: FingerMap) -> _SweepTools:
    model = scene.model
    hit = _SWEEP.get(id(model))
    if hit is not None and hit[0] is model:
        return hit[1]
    hand = scene.hand
    owner = {
        int(j): i for i, f in enumerate(hand.fingers) for j in hand.finger_joint_indices(f.name)
    }
    adr = scene.finger_qpos_adr
    samples = {}
    for j in owner:
        jid = int(np.flatnonzero(model.jnt_qposadr == adr[j])[0])
        lo, hi = model.jnt_range[jid]
        samples[j] = np.linspace(lo, hi, FREE_RANGE_SAMPLES)
    outside = fmap.object_geom.copy()
    outside[scene.table_geom_id] = True
    models = []
    for f in range(len(hand.fingers)):
        m = copy.copy(model)
        off = ~((fmap.geom_finger == f) | outside)
        m.geom_contype[off] = 0
        m.geom_conaffinity[off] = 0
        models.append((m, mujoco.MjData(m)))
    tools = _SweepTools(owner, samples, outside.tolist(), fmap.geom_finger.tolist(), models)
    if len(_SWEEP) >= 16:
        _SWEEP.clear()
    _SWEEP[id(model)] = (model, tools)
    return tools


def _finger_blocked(data: mujoco.MjData, geom_finger: list, outside: list, finger: int) -> bool:
    """Whether one finger penetrates a geom of ``outside`` (the object's and the table)."""
    if data.ncon == 0:
        return False
    con = data.contact
    for (a, b), dist in zip(con.geom.tolist(), con.dist.tolist(), strict=True):
        if dist < 0 and (
            (geom_finger[a] == finger and outside[b]) or (geom_finger[b] == finger and outside[a])
        ):
            return True
    return False
