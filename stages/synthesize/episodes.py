"""Episode contents of the synthesize stage: per-frame features, metadata, sample MCAP logs."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from stages.datasets import Feature
from stages.decompose.reader import object_dirs
from stages.sim.hand_spec import load_hand_spec
from stages.sim.mcap.episode import write_episode_mcap
from stages.sim.scene_config import scene_from_config
from stages.synthesize.config import SynthesizeConfig
from stages.synthesize.labels import Labels
from stages.synthesize.push import ContactConfig, PushResult, planar_yaw

__all__ = [
    "EPISODE_META_KEYS",
    "episode_task",
    "features_for",
    "FEATURES",
    "episode_arrays",
    "write_sample_mcaps",
    "replay_episode",
]

EPISODE_META_KEYS = (
    "episode_id",
    "object_id",
    "config_id",
    "config_index",
    "direction_x",
    "direction_y",
    "distance",
    "yaw",
    "friction",
    "seed",
    "augmentation_sigma",
    "reason",
    "ik_error_max",
)


def features_for(hand: str = "dexforge_right") -> dict[str, Feature]:
    """Per-frame features of synthesized episodes for a hand."""
    spec = load_hand_spec(hand)
    n_f = len(spec.fingers)
    fingers = spec.finger_names
    m = spec.pad.n_markers
    joints = tuple(spec.finger_joints)
    wrist = ("tx", "ty", "tz", "rx", "ry", "rz")
    return {
        "observation.finger_joints": Feature("float32", (len(joints),), joints),
        "observation.wrist": Feature("float32", (6,), wrist),
        "observation.object_pose_planar": Feature("float32", (3,), ("x", "y", "yaw")),
        "observation.object_pose": Feature(
            "float32", (7,), ("x", "y", "z", "qw", "qx", "qy", "qz")
        ),
        "observation.goal_pose": Feature("float32", (3,), ("x", "y", "yaw")),
        "observation.contact": Feature("uint8", (n_f,), fingers),
        "observation.force": Feature("float32", (n_f,), fingers),
        "observation.tip_pos": Feature("float32", (n_f, 3), None),
        "observation.tactile": Feature("float32", (n_f, m, 4), None),
        "observation.sim_hand_q": Feature("float32", (6 + len(joints),), None),
        "action": Feature("float32", (6 + len(joints),), wrist + joints),
    }


FEATURES = features_for()


def episode_task(meta: dict[str, Any]) -> str:
    """The LeRobot task string of an episode (its language instruction)."""
    return f"push {meta['object_id']} to the goal pose"


def episode_arrays(
    contact: ContactConfig,
    push: PushResult,
    labels: Labels,
    sigma: float,
    k: int,
    friction: float,
    index: int,
    cfg: SynthesizeConfig,
    push_index: int = 0,
) -> dict[str, Any]:
    """Frames and metadata of one episode (augmentation ``k`` of accepted push ``push_index``
    of configuration ``index``)."""
    fr = push.frames
    obj = fr["object_pose"]
    planar = np.column_stack([obj[:, 0], obj[:, 1], planar_yaw(obj[:, 3:])])
    q = labels.hand_q
    action = np.concatenate([q[1:], q[-1:]])  # next frame's configuration as the target
    t = len(q)
    frames = {
        "observation.finger_joints": q[:, 6:],
        "observation.wrist": q[:, :6],
        "observation.object_pose_planar": planar,
        "observation.object_pose": obj,
        "observation.goal_pose": np.repeat(planar[-1:], t, axis=0),
        "observation.contact": labels.contact.astype(np.uint8),
        "observation.force": labels.force,
        "observation.tip_pos": labels.tip_pos,
        "observation.tactile": labels.tactile,
        "observation.sim_hand_q": fr["hand_q"],
        "action": action,
    }
    n_aug = len(cfg.augment_sigmas)
    meta = {
        "episode_id": (int(contact.config_id) * cfg.pushes_per_config + push_index) * n_aug + k,
        "object_id": contact.object_id,
        "config_id": int(contact.config_id),
        "config_index": int(index),
        "direction_x": float(push.direction[0]),
        "direction_y": float(push.direction[1]),
        "distance": float(cfg.distance),
        "yaw": float(push.yaw),
        "friction": friction,
        "seed": int(cfg.seed),
        "augmentation_sigma": float(sigma),
        "reason": push.reason,
        "ik_error_max": float(labels.ik_error.max()),
    }
    return {"frames": frames, "meta": meta, "length": t}


def replay_episode(scene, frames: dict[str, np.ndarray], t: int, data: mujoco.MjData) -> None:
    """Sets frame ``t`` of a stored episode into ``data`` (kinematics only)."""
    data.qpos[scene.wrist_qpos_adr] = frames["observation.wrist"][t]
    data.qpos[scene.finger_qpos_adr] = frames["observation.finger_joints"][t]
    a = scene.object_qpos_adr
    data.qpos[a : a + 7] = frames["observation.object_pose"][t]
    mujoco.mj_kinematics(scene.model, data)
    mujoco.mj_collision(scene.model, data)


def write_sample_mcaps(ctx, episodes: list[dict[str, Any]]) -> list[Path]:
    """MCAP logs of some episodes under ``ctx.out_dir/mcap`` (for Foxglove)."""
    if not episodes:
        return []
    objects = object_dirs(ctx.upstream["decompose"].shard_dirs)
    contacts_cfg = ctx.upstream["contacts"].config
    out = []
    for ep in episodes:
        meta = ep["meta"]
        scene = scene_from_config(contacts_cfg, objects[meta["object_id"]] / "object.xml")
        path = ctx.out_dir / "mcap" / f"episode-{meta['episode_id']:08d}.mcap"
        write_episode_mcap(
            path,
            scene,
            ep["frames"],
            fps=ctx.cfg.fps,
            metadata={k: str(v) for k, v in meta.items()},
        )
        out.append(path)
    return out
