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

from stages.held.fingers import FingerMap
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


def free_range(
    scene: Scene,
    fmap: FingerMap,
    data: mujoco.MjData,
    joints: np.ndarray,
    prefilter: bool = True,
) -> float:
    """Mean fraction of each joint's range over which its finger clears object and table.

    Args:
        scene: the scene.
        fmap: its finger map.
        data: the state to sweep from (not changed; a copy is swept).
        joints: finger-joint indices (spec.finger_joints order) to sweep.  # (K,)
        prefilter: skip the collision pass of the samples that provably cannot touch the
            object or the table (:func:`_clear_table`; the answer is the same either way).

    Returns:
        The mean over ``joints`` of the free share of ``FREE_RANGE_SAMPLES`` values spread
        evenly over the joint's range [0, 1].
    """
    tools = _sweep_tools(scene, fmap)
    adr = scene.finger_qpos_adr
    joint_list = np.asarray(joints, dtype=int).tolist()
    clear = None
    if prefilter and tools.boxable:
        # the end pose's kinematics (data's own are one step stale after mj_step)
        kin = scratch_data(scene.model)
        kin.qpos[:] = data.qpos
        mujoco.mj_kinematics(scene.model, kin)
        clear = _clear_table(tools, kin, joint_list)
    fracs = []
    current = -1
    for i, j in enumerate(joint_list):
        finger = tools.owner[j]
        model, scratch = tools.finger_models[finger]
        if finger != current:
            scratch.qpos[:] = data.qpos
            current = finger
        free = 0
        skip = clear[i].tolist() if clear is not None else _NONE_CLEAR
        for s, value in enumerate(tools.samples[j].tolist()):
            if skip[s]:
                free += 1  # provably no contact: mj_collision would report none of this finger
                continue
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

    The prefilter's part (:func:`_clear_table`): ``boxable`` (every outside geom has a box;
    no plane, height field or SDF), the outside geoms' ids, ``geom_aabb`` rows and margins;
    per joint ``joint_geoms`` (:func:`_joint_geoms`) and ``qpos_adr``; ``plans``, the row
    layout per tuple of swept joints (filled on first use).
    """

    owner: dict[int, int]
    samples: dict[int, np.ndarray]
    outside: list
    geom_finger: list
    finger_models: list
    boxable: bool
    out_ids: np.ndarray
    out_aabb: np.ndarray
    out_margin: np.ndarray
    joint_geoms: dict[int, tuple | None]
    qpos_adr: dict[int, int]
    plans: dict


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
    out_ids = np.flatnonzero(outside)
    # the prefilter bounds every outside geom by its box (geom_aabb, in its frame) and every
    # finger geom by its sphere (geom_rbound); planes, height fields and SDFs have neither
    unbounded = (
        mujoco.mjtGeom.mjGEOM_PLANE,
        mujoco.mjtGeom.mjGEOM_HFIELD,
        mujoco.mjtGeom.mjGEOM_SDF,
    )
    boxable = not np.isin(model.geom_type[out_ids], [int(t) for t in unbounded]).any()
    joint_geoms = {j: _joint_geoms(model, fmap, owner[j], adr[j]) for j in owner}
    tools = _SweepTools(
        owner,
        samples,
        outside.tolist(),
        fmap.geom_finger.tolist(),
        models,
        bool(boxable),
        out_ids,
        model.geom_aabb[out_ids].copy(),
        model.geom_margin[out_ids].copy(),
        joint_geoms,
        {j: int(adr[j]) for j in owner},
        {},
    )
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


_NONE_CLEAR = [False] * FREE_RANGE_SAMPLES

_TOL = 1e-6
"""Extra clearance [m] the prefilter asks for beyond the bounds and margins (it absorbs the
rounding of its own rotation of the geoms, ~1e-16 m, many times over)."""


def _joint_geoms(model: mujoco.MjModel, fmap: FingerMap, finger: int, qpos_adr: int):
    """(joint id, the finger's geoms the joint moves, its other geoms, the bounding radii and
    margins of both in that order), or None where the
    prefilter cannot bound the sweep (not a hinge, or a finger geom without a bounding sphere)."""
    jid = int(np.flatnonzero(model.jnt_qposadr == qpos_adr)[0])
    geoms = np.flatnonzero(fmap.geom_finger == finger)
    if model.jnt_type[jid] != mujoco.mjtJoint.mjJNT_HINGE or np.any(model.geom_rbound[geoms] <= 0):
        return None
    below = np.zeros(model.nbody, dtype=bool)
    below[model.jnt_bodyid[jid]] = True
    for b in range(model.nbody):  # parents come before children in MuJoCo's body order
        below[b] |= b > 0 and below[model.body_parentid[b]]
    moving = below[model.geom_bodyid[geoms]]
    order = np.concatenate([geoms[moving], geoms[~moving]])
    return jid, geoms[moving], geoms[~moving], model.geom_rbound[order], model.geom_margin[order]


def _outside_boxes(tools: _SweepTools, kin: mujoco.MjData) -> tuple:
    """The outside geoms' boxes at the end pose: (centers (M,3), rotations (M,3,3), half
    sizes (M,3), margins (M,)). The sweep moves only finger joints, so they stay put."""
    rot = kin.geom_xmat[tools.out_ids].reshape(-1, 3, 3)
    center = kin.geom_xpos[tools.out_ids] + np.einsum("mij,mj->mi", rot, tools.out_aabb[:, :3])
    return center, rot, tools.out_aabb[:, 3:], tools.out_margin


def _clear_table(tools: _SweepTools, kin: mujoco.MjData, joints: list[int]) -> np.ndarray:
    """Which sweep samples provably leave the swept finger clear of every outside geom: bool
    (len(joints), FREE_RANGE_SAMPLES), all samples of all ``joints`` in one pass.

    A sample is clear when each of the finger's geoms (its bounding sphere, placed by rotating
    the end pose ``kin`` about the joint's world axis through its anchor by ``value - q0``, as
    a hinge moves its subtree; the finger's other geoms stay put) is farther from each outside
    geom's box (:func:`_outside_boxes`) than the pair's margin plus ``_TOL``. The geoms then do
    not overlap and lie beyond the margin, so MuJoCo's collision pass reports no contact of
    this finger with the object or the table at that sample. Joints the prefilter cannot
    bound are never clear.
    """
    plan = tools.plans.get(tuple(joints))
    if plan is None:
        plan = tools.plans[tuple(joints)] = _plan(tools, joints)
    bounded, jid, geom, value, q0_adr, moving, radius, starts = plan
    out = np.zeros((len(joints), FREE_RANGE_SAMPLES), dtype=bool)
    if not len(starts):
        return out
    center, rot, half, margin = _outside_boxes(tools, kin)
    anchor, axis = kin.xanchor[jid], kin.xaxis[jid]  # (R, 3)
    angle = (value - kin.qpos[q0_adr]) * moving  # the finger's other geoms: angle 0
    cos, sin = np.cos(angle)[:, None], np.sin(angle)[:, None]
    rel = kin.geom_xpos[geom] - anchor
    cross = axis[:, _YZX] * rel[:, _ZXY] - axis[:, _ZXY] * rel[:, _YZX]
    along = (rel * axis).sum(axis=1)[:, None] * axis
    pts = anchor + rel * cos + cross * sin + along * (1.0 - cos)  # (R, 3)
    local = np.einsum("rmi,mij->rmj", pts[:, None, :] - center, rot)  # in each box's frame
    gap = np.sqrt((np.maximum(np.abs(local) - half, 0.0) ** 2).sum(axis=-1))  # (R, M)
    need = _TOL + radius[:, 0:1] + np.maximum(margin, radius[:, 1:2])
    clear = np.all(gap > need, axis=1)
    out[bounded] = np.logical_and.reduceat(clear, starts).reshape(-1, FREE_RANGE_SAMPLES)
    return out


_YZX, _ZXY = [1, 2, 0], [2, 0, 1]


def _plan(tools: _SweepTools, joints: list[int]):
    """The rows :func:`_clear_table` evaluates for ``joints``: one per (joint, sample, finger
    geom), grouped by (joint, sample) from ``starts`` on."""
    bounded = np.array([tools.joint_geoms[j] is not None for j in joints], dtype=bool)
    rows: list[tuple] = []
    starts = []
    for j in joints:
        spec = tools.joint_geoms[j]
        if spec is None:
            continue
        jid, moving, fixed, rbound, gmargin = spec
        geoms = np.concatenate([moving, fixed])
        for v in tools.samples[j].tolist():
            starts.append(len(rows))
            for k, g in enumerate(geoms.tolist()):
                rows.append((jid, g, v, tools.qpos_adr[j], k < len(moving), rbound[k], gmargin[k]))
    cols = list(zip(*rows, strict=True)) if rows else [()] * 7
    return (
        bounded,
        np.array(cols[0], dtype=int),
        np.array(cols[1], dtype=int),
        np.array(cols[2], dtype=float),
        np.array(cols[3], dtype=int),
        np.array(cols[4], dtype=float),
        np.stack([np.array(cols[5], dtype=float), np.array(cols[6], dtype=float)], axis=1)
        if rows
        else np.zeros((0, 2)),
        np.array(starts, dtype=int),
    )
