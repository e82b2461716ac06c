"""Actuated 6-DoF wrist for hands whose MJCF has no floating base.

A hand such as MuJoCo Menagerie's Shadow Hand E3M5 is rooted at its forearm. The scene builder
puts such a hand on this mount: a body with 3 slides along the world axes and 3 hinges (intrinsic
x-y-z) about the mount origin, each driven by a position actuator, so the action vector keeps its
``(p, r, q)`` layout whatever hand is plugged in.
"""

from __future__ import annotations

from typing import NamedTuple

import mujoco
import numpy as np

from stages.sim.hand_spec import MOUNT_WRIST_JOINTS

__all__ = ["DEFAULT_WRIST_GAINS", "WristGains", "add_wrist_mount"]


class WristGains(NamedTuple):
    """Position-actuator gains of the wrist mount.

    Attributes:
        kp_slide: slide stiffness [N/m].
        kp_hinge: hinge stiffness [N m/rad].
        force_slide: slide force limit [N].
        torque_hinge: hinge torque limit [N m].
        travel: slide range, symmetric [m].
    """

    kp_slide: float = 1500.0
    kp_hinge: float = 60.0
    force_slide: float = 80.0
    torque_hinge: float = 15.0
    travel: float = 0.5


DEFAULT_WRIST_GAINS = WristGains()


def add_wrist_mount(
    spec: mujoco.MjSpec,
    root_body: str,
    wrist_pos,
    root_pos,
    root_quat,
    gains: WristGains = DEFAULT_WRIST_GAINS,
) -> None:
    """Turn the hand's root body into the 6-DoF wrist: place it and give it 6 actuated joints.

    The joints are added to the root body itself, with axes and anchor chosen so that the slides
    move along the world axes and the hinges turn (intrinsic x-y-z) about ``wrist_pos`` with axes
    that are world-aligned at zero action: the same wrist as the one built into dexforge hands.
    The actuators (named ``A_<joint>``) are appended after the hand's own actuators.

    Args:
        spec: the scene spec being built (loaded from the hand MJCF).
        root_body: name of the hand's root body (a child of the world).
        wrist_pos: wrist origin in the world [m].  # (3,)
        root_pos: root body position relative to the wrist origin, world axes [m].  # (3,)
        root_quat: root body orientation (w, x, y, z) in the world at zero action.  # (4,)
        gains: actuator gains and limits.
    """
    body = spec.body(root_body)
    if body is None or body.parent.name != "world":
        raise ValueError(f"root body {root_body!r} must be a direct child of the world")
    if any(True for _ in body.joints):
        raise ValueError(f"root body {root_body!r} already has joints; it cannot be mounted")
    quat = np.asarray(root_quat, dtype=np.float64)
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, quat)
    rot = rot.reshape(3, 3)
    body.pos = (np.asarray(wrist_pos, dtype=np.float64) + root_pos).tolist()
    body.quat = quat.tolist()
    body.gravcomp = 1.0
    anchor = rot.T @ -np.asarray(root_pos, dtype=np.float64)  # wrist origin in the body frame
    hinge_range = 180.0 if spec.compiler.degree else np.pi
    for i, name in enumerate(MOUNT_WRIST_JOINTS):
        slide = i < 3
        body.add_joint(
            name=name,
            type=mujoco.mjtJoint.mjJNT_SLIDE if slide else mujoco.mjtJoint.mjJNT_HINGE,
            axis=rot.T[:, i % 3].tolist(),
            pos=anchor.tolist(),
            range=[-gains.travel, gains.travel] if slide else [-hinge_range, hinge_range],
            limited=mujoco.mjtLimited.mjLIMITED_TRUE,
            damping=[5.0 if slide else 0.2],
            armature=0.05 if slide else 0.005,
        )
    for i, name in enumerate(MOUNT_WRIST_JOINTS):
        slide = i < 3
        act = spec.add_actuator(name=f"A_{name}", target=name)
        act.trntype = mujoco.mjtTrn.mjTRN_JOINT
        act.set_to_position(
            kp=gains.kp_slide if slide else gains.kp_hinge, dampratio=1.0, inheritrange=True
        )
        limit = gains.force_slide if slide else gains.torque_hinge
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [-limit, limit]
