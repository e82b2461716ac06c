"""MCAP export of a stored hand-object episode (frames in the synthesize feature layout).

Replays each stored frame kinematically in the episode's scene (hand joints, wrist, object pose)
and writes it with :class:`stages.sim.mcap.writer.EpisodeWriter`: ``/tf`` for every body, the
hand, object and table geometry, contact arrows scaled by the force proxy, and numeric channels
for Foxglove's Plot panel (forces, contact flags, tactile summaries and fields, joints, goal
error). Message times are simulation times (frame index / fps).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import mujoco
import numpy as np

from stages.sim.mcap.contacts import ContactMarkers
from stages.sim.mcap.writer import EpisodeWriter
from stages.sim.scene import Scene

__all__ = ["write_episode_mcap"]


def _yaw_quat(yaw: float) -> np.ndarray:
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


def _contacts(scene: Scene, data: mujoco.MjData, force: np.ndarray) -> ContactMarkers:
    """One arrow per touching fingertip: at its deepest contact, along the push on the object."""
    m = scene.model
    n = data.ncon
    pos, nrm, mag = [], [], []
    if n:
        geom = data.contact.geom[:n]
        body = m.geom_bodyid[geom]
        for f, tip in enumerate(scene.tip_body_ids):
            for side in (0, 1):
                sel = np.flatnonzero(
                    (body[:, side] == tip) & (body[:, 1 - side] == scene.object_body_id)
                )
                if sel.size == 0:
                    continue
                c = sel[np.argmin(data.contact.dist[sel])]
                normal = data.contact.frame[c, :3] * (1.0 if side == 0 else -1.0)
                pos.append(data.contact.pos[c])
                nrm.append(normal)
                mag.append(max(float(force[f]), 1e-4))
                break
    if not pos:
        return ContactMarkers(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0))
    return ContactMarkers(np.array(pos), np.array(nrm), np.array(mag))


def write_episode_mcap(
    path: Path,
    scene: Scene,
    frames: Mapping[str, np.ndarray],
    fps: float,
    metadata: Mapping[str, str] | None = None,
    force_scale: float = 1500.0,
) -> Path:
    """Writes one episode to ``path`` (atomically) and returns it.

    Args:
        path: destination .mcap file.
        scene: the scene the episode was recorded in.
        frames: per-frame arrays with the synthesize features (``observation.*``).
        fps: frames per second of the episode.
        metadata: episode metadata (artifact id, object, seed, outcome, reason, ...).
        force_scale: arrow length per metre of force proxy, as a writer magnitude factor.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    model = scene.model
    data = mujoco.MjData(model)
    names = scene.hand.finger_names
    joints = scene.hand.finger_joints
    n = len(frames["observation.wrist"])
    mocap_goal = scene.goal_mocap_id >= 0  # the scene has a goal body: move it, else a frame
    with EpisodeWriter(
        path, model, metadata=dict(metadata or {}), overwrite=True, goal_body=scene.object_body_id
    ) as writer:
        for t in range(n):
            goal_pos, goal_quat = _set_pose(scene, data, frames, t)
            mujoco.mj_kinematics(model, data)
            mujoco.mj_collision(model, data)
            force = np.asarray(frames["observation.force"][t], dtype=np.float64)
            numeric = _numeric(frames, t, names, joints, force)
            contacts = _contacts(scene, data, force * force_scale)
            extra = None if mocap_goal else {"goal": (goal_pos, goal_quat)}
            writer.write_frame(t / fps, data, contacts=contacts, numeric=numeric, frames=extra)
    return path


def _set_pose(
    scene: Scene, data: mujoco.MjData, frames: Mapping[str, np.ndarray], t: int
) -> tuple[np.ndarray, np.ndarray]:
    """Sets frame ``t``'s hand and object pose (and the goal body's, if the scene has one) in
    ``data``; returns the goal position [m] and yaw quaternion."""
    data.qpos[scene.wrist_qpos_adr] = frames["observation.wrist"][t]
    data.qpos[scene.finger_qpos_adr] = frames["observation.finger_joints"][t]
    a = scene.object_qpos_adr
    data.qpos[a : a + 7] = frames["observation.object_pose"][t]
    goal = frames["observation.goal_pose"][t]
    goal_pos = np.array([goal[0], goal[1], frames["observation.object_pose"][t][2]])
    goal_quat = _yaw_quat(float(goal[2]))
    if scene.goal_mocap_id >= 0:
        data.mocap_pos[scene.goal_mocap_id] = goal_pos
        data.mocap_quat[scene.goal_mocap_id] = goal_quat
    return goal_pos, goal_quat


def _numeric(
    frames: Mapping[str, np.ndarray],
    t: int,
    names: tuple[str, ...],
    joints: tuple[str, ...],
    force: np.ndarray,
) -> dict[str, dict]:
    """Frame ``t``'s numeric channels for Foxglove's Plot panel."""
    tactile = np.asarray(frames["observation.tactile"][t], dtype=np.float64)
    goal = frames["observation.goal_pose"][t]
    planar = frames["observation.object_pose_planar"][t]
    err = np.array(goal[:2] - planar[:2])
    dyaw = float(np.arctan2(np.sin(goal[2] - planar[2]), np.cos(goal[2] - planar[2])))
    return {
        "/fingers/force": {f: float(v) for f, v in zip(names, force, strict=True)},
        "/fingers/contact": {
            f: float(v) for f, v in zip(names, frames["observation.contact"][t], strict=True)
        },
        "/tactile/summary": {
            **{f"{f}_depth_max": float(tactile[i, :, 0].max()) for i, f in enumerate(names)},
            **{
                f"{f}_shear_mean": float(np.linalg.norm(tactile[i, :, 1:3], axis=1).mean())
                for i, f in enumerate(names)
            },
            **{f"{f}_markers": float(tactile[i, :, 3].sum()) for i, f in enumerate(names)},
        },
        "/tactile/field": {f: [float(x) for x in tactile[i, :, 0]] for i, f in enumerate(names)},
        "/joints/position": {
            j: float(v) for j, v in zip(joints, frames["observation.finger_joints"][t], strict=True)
        },
        "/joints/target": {
            j: float(v) for j, v in zip(joints, frames["action"][t][6:], strict=True)
        },
        "/object/goal_error": {
            "dx": float(err[0]),
            "dy": float(err[1]),
            "dyaw": dyaw,
            "distance": float(np.linalg.norm(err)),
        },
    }
