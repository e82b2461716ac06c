"""Mounting a wrist-less hand at a body inside its tree (``mount.body`` in the hand.yaml).

A hand MJCF may start above the hand: MuJoCo Menagerie's Shadow Hand is rooted at a 3 kg forearm
that carries the hand's own two wrist joints. With ``mount.body: rh_palm`` the scene mounts the
hand at its palm instead: the bodies from ``root_body`` down to (not including) the mount body
keep their place in the tree but lose their geoms, their joints with those joints' actuators,
and their mass, and the mount body loses its own joints (Menagerie's WRJ1 sits on the palm), so
the mounted wrist carries the palm and the fingers rigidly, as it carries a hand without a
forearm. ``mount.pos`` and ``mount.quat`` then give the mount body's pose in the
mounted wrist frame; :func:`root_pose` turns it into ``root_body``'s.
"""

from __future__ import annotations

import mujoco
import numpy as np

from .hand_types import HandSpecError

__all__ = ["STRIPPED_MASS", "mount_chain", "root_pose", "strip_chain"]

STRIPPED_MASS = 1e-4
"""Mass [kg] left on each stripped body (a body that carries the mount joints needs one)."""


def mount_chain(model: mujoco.MjModel, root: str, body: str, keep: list[str], where: str):
    """The bodies from ``root`` down to the parent of ``body`` (root first).

    Args:
        model: the compiled hand MJCF.
        root: the hand's root body.
        body: the mount body.
        keep: bodies that must stay below the mount body (palm, fingertips).
        where: the spec's name for error messages.

    Raises:
        HandSpecError: when ``body`` is not below ``root``, or a kept body is not below
            ``body``.
    """
    rid = model.body(root).id
    bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body)
    if bid < 0:
        raise HandSpecError(f"{where}: mount.body names body {body!r}, which the MJCF lacks")
    chain = []
    b = int(model.body_parentid[bid])
    while b not in (rid, 0):
        chain.append(b)
        b = int(model.body_parentid[b])
    if b != rid and bid != rid:
        raise HandSpecError(f"{where}: mount.body {body!r} is not inside root_body {root!r}'s tree")
    chain = [rid, *reversed(chain)] if bid != rid else []
    for name in keep:
        b = model.body(name).id
        while b not in (bid, 0):
            b = int(model.body_parentid[b])
        if b != bid:
            raise HandSpecError(
                f"{where}: mount.body {body!r} must carry {name!r} (the palm and every "
                "fingertip lie below the mount body)"
            )
    return [model.body(b).name for b in chain]


def root_pose(model: mujoco.MjModel, root: str, body: str, pos, quat):
    """Pose of ``root`` in the mounted wrist frame that puts ``body`` at (``pos``, ``quat``)
    there (the MJCF's joints at their reference positions).  # (3,), (4,)"""
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    r, b = model.body(root).id, model.body(body).id
    rot_r = data.xmat[r].reshape(3, 3)
    rel_pos = rot_r.T @ (data.xpos[b] - data.xpos[r])  # body in the root frame
    rel_quat, inv = np.zeros(4), np.zeros(4)
    mujoco.mju_negQuat(inv, data.xquat[r])
    mujoco.mju_mulQuat(rel_quat, inv, data.xquat[b])
    out_quat = np.zeros(4)
    mujoco.mju_negQuat(inv, rel_quat)
    mujoco.mju_mulQuat(out_quat, np.asarray(quat, dtype=np.float64), inv)
    offset = np.zeros(3)
    mujoco.mju_rotVecQuat(offset, rel_pos, out_quat)
    return np.asarray(pos, dtype=np.float64) - offset, out_quat


def strip_chain(spec: mujoco.MjSpec, chain: tuple[str, ...]) -> None:
    """In place: remove the joints (with the actuators that drive them) of every body in
    ``chain`` (:func:`mount_chain`'s bodies, then the mount body), and the geoms and mass of all
    but the last (the mount body keeps its own)."""
    for k, name in enumerate(chain):
        body = spec.body(name)
        joints = {j.name for j in body.joints}
        for act in list(spec.actuators):
            if act.target in joints:
                spec.delete(act)
        for item in list(body.joints):
            spec.delete(item)
        if k == len(chain) - 1:
            break
        for item in list(body.geoms):
            spec.delete(item)
        body.explicitinertial = True
        body.mass = STRIPPED_MASS
        body.inertia = [STRIPPED_MASS * 1e-4] * 3
        body.ipos = [0.0, 0.0, 0.0]
        body.iquat = [1.0, 0.0, 0.0, 0.0]
