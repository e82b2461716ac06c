"""Labels of a stable push: non-slip fingertip trajectories, force augmentation, IK, tactile.

Under the non-slip assumption a contacting fingertip moves rigidly with the object in the plane:

    P_tip_t = P_obj_t + R_z(w_t) (P_tip_0 - P_obj_0),      w_t = yaw_t - yaw_0

Force augmentation shifts each contacting pad along the contact's outward surface normal by
``-delta_f`` with ``delta_f ~ N(0, sigma)`` (positive delta presses in, so the normal-force
proxy grows by delta). The hand configuration of every frame is then re-solved by batched IK
(targets: the pad points; a regulariser toward the simulated configuration whose wrist weight is
high, so fingers rather than the wrist absorb the change). Finally each frame is evaluated
kinematically in MuJoCo: the tactile field of the pads and, per finger, the normal-force proxy
``G = r - distance(P_tip, surface)`` = the penetration depth of the fingertip geometry into the
object (MuJoCo's contact distance), which is >= 0 and 0 without contact.
"""

from __future__ import annotations

from typing import NamedTuple

import mujoco
import numpy as np

from stages.ik import solve_batched
from stages.ik.hand import HandIK
from stages.sim.tactile import TactilePads
from stages.synthesize.push import ContactConfig, PushSimulator, planar_yaw

__all__ = ["Labels", "non_slip_tips", "rot_z", "label_push"]


class Labels(NamedTuple):
    """Per-frame labels of one episode (T frames, F fingers, M markers, A action dims)."""

    hand_q: np.ndarray  # (T, A) wrist 6 + finger joints after IK
    tip_pos: np.ndarray  # (T, F, 3) pad points after IK [m]
    tip_target: np.ndarray  # (T, F, 3) non-slip (+ augmented) pad targets [m]
    force: np.ndarray  # (T, F) normal-force proxy [m]
    contact: np.ndarray  # (T, F) bool
    tactile: np.ndarray  # (T, F, M, 4)
    ik_error: np.ndarray  # (T, F) [m]
    delta: np.ndarray  # (F,) augmentation offsets [m]


def rot_z(yaw: np.ndarray) -> np.ndarray:
    """Rotations about world z.  # (..., 3, 3)"""
    c, s = np.cos(yaw), np.sin(yaw)
    out = np.zeros((*np.shape(yaw), 3, 3))
    out[..., 0, 0], out[..., 0, 1], out[..., 1, 0], out[..., 1, 1] = c, -s, s, c
    out[..., 2, 2] = 1.0
    return out


def non_slip_tips(tip0: np.ndarray, obj_pos: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Fingertip trajectories that follow the object rigidly in the plane.

    Args:
        tip0: fingertip positions at frame 0 [m].  # (F, 3)
        obj_pos: object positions per frame [m].  # (T, 3)
        yaw: object yaw per frame [rad].  # (T,)

    Returns:
        (T, F, 3) fingertip positions.
    """
    rel = tip0 - obj_pos[0]  # (F, 3)
    rz = rot_z(yaw - yaw[0])  # (T, 3, 3)
    return obj_pos[:, None, :] + np.einsum("tij,fj->tfi", rz, rel)


def label_push(
    sim: PushSimulator,
    pads: TactilePads,
    ik: HandIK,
    contact: ContactConfig,
    frames: dict,
    sigmas: tuple[float, ...],
    rng: np.random.Generator,
    iterations: int,
) -> list[Labels]:
    """Labels for every augmentation sigma of one accepted push (one entry per sigma)."""
    obj = frames["object_pose"]  # (T, 7)
    yaw = planar_yaw(obj[:, 3:])
    pad0 = frames["pad_pos"][0]
    tips = non_slip_tips(pad0, obj[:, :3], yaw)  # (T, F, 3)
    contacting = np.asarray(contact.in_contact, bool)
    rot0 = np.zeros(9)
    mujoco.mju_quat2Mat(rot0, obj[0, 3:])
    normal0 = contact.contact_normal_obj @ rot0.reshape(3, 3).T  # (F, 3) world at frame 0
    normals = np.einsum("tij,fj->tfi", rot_z(yaw - yaw[0]), normal0)  # (T, F, 3)
    T, F = tips.shape[:2]
    deltas = np.stack(
        [np.where(contacting, rng.normal(0.0, s, F) if s > 0 else 0.0, 0.0) for s in sigmas]
    )  # (K, F)
    base = np.where(contacting[None, :, None], tips, frames["pad_pos"])  # (T, F, 3)
    targets = (
        base[None] - deltas[:, None, :, None] * normals[None] * contacting[None, None, :, None]
    )
    K = len(sigmas)
    q_sim = frames["hand_q"][:, ik.qpos_order]  # (T, n_dof) in problem order
    q0 = np.broadcast_to(q_sim, (K, T, q_sim.shape[1])).reshape(K * T, -1)
    res = solve_batched(
        ik.problem,
        q0.copy(),
        targets.reshape(K * T, F, 3),
        max_iters=iterations,
        tol=5e-4,
        posture_reference=q0,
    )
    q_act = res.q[:, ik.action_order].reshape(K, T, -1)
    out = []
    d = sim.check
    scene = sim.scene
    for k in range(K):
        pads.reset()
        tactile = np.zeros((T, *pads.shape))
        force = np.zeros((T, F))
        touch = np.zeros((T, F), bool)
        tip_pos = np.zeros((T, F, 3))
        for t in range(T):
            d.qpos[sim.qadr] = q_act[k, t]
            d.qpos[sim.obj_adr] = obj[t]
            mujoco.mj_kinematics(scene.model, d)
            mujoco.mj_collision(scene.model, d)
            tactile[t] = pads.field(d)
            touch[t], force[t] = sim.tip_contacts(d)
            tip_pos[t] = d.site_xpos[scene.pad_site_ids]
        out.append(
            Labels(
                hand_q=q_act[k],
                tip_pos=tip_pos,
                tip_target=targets[k],
                force=force,
                contact=touch,
                tactile=tactile,
                ik_error=res.tip_error.reshape(K, T, F)[k],
                delta=deltas[k],
            )
        )
    return out
