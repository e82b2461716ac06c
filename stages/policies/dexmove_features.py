"""What DexMove-Policy sees and generates, in its frames (see :mod:`.dexmove_policy`).

:func:`condition_features` turns a batch into the raw history features, goal features and last
hand state; :func:`future_offsets` gives the training targets (future hand states as offsets
from the last one); :func:`future_states` inverts them into physical action chunks.
"""

from __future__ import annotations

from collections.abc import Mapping

import torch

from stages.policies import frames
from stages.policies.common import se2_pose_features, wrap_angle
from stages.policies.dexmove_config import DexMoveConfig

__all__ = ["condition_features", "future_offsets", "future_states"]


def _origin(config: DexMoveConfig) -> torch.Tensor:
    return torch.tensor(config.wrist_origin, dtype=torch.float32)


def condition_features(
    config: DexMoveConfig, batch: Mapping[str, torch.Tensor]
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Raw history features (B, H, Dh), goal features (B, 4) and last state (B, Ds)."""
    if not config.hand_history:
        batch = dict(batch)
        for key in ("joints", "wrist"):
            batch[key] = batch[key][:, -1:].expand_as(batch[key])
    if not config.tactile_history:
        batch = {**batch, "contacts": torch.zeros_like(batch["contacts"])}
        batch["forces"] = torch.zeros_like(batch["forces"])
    if config.object_frame:
        return _object_frame_features(config, batch)
    pose = batch["object_pose"]
    ref = pose[:, -1:, :2]  # current object position (B, 1, 2)
    wrist = batch["wrist"].clone()
    wrist[..., :2] = wrist[..., :2] - ref
    yaw = pose[..., 2]
    hist = torch.cat(
        [
            batch["joints"],
            wrist,
            pose[..., :2] - ref,
            torch.sin(yaw)[..., None],
            torch.cos(yaw)[..., None],
            se2_pose_features(pose, batch["goal"]),
            batch["contacts"],
            batch["forces"],
        ],
        dim=-1,
    )
    dgoal = batch["goal"] - pose[:, -1]
    goal = torch.stack(
        [dgoal[:, 0], dgoal[:, 1], torch.sin(dgoal[:, 2]), torch.cos(dgoal[:, 2])], dim=-1
    )
    last = torch.cat([batch["joints"][:, -1], batch["wrist"][:, -1]], dim=-1)
    return hist, goal, last


def _object_frame_features(
    config: DexMoveConfig, batch: Mapping[str, torch.Tensor]
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """:func:`condition_features` in the current object frame; the last state's wrist part is
    its object-frame position and x-y-z angles."""
    pose = batch["object_pose"]
    ref = pose[:, -1]  # (B, 3)
    local = frames.planar_in_frame(pose, ref[:, None])  # (B, H, 3)
    pos, rot = frames.wrist_in_frame(batch["wrist"], ref[:, None], _origin(config))
    hist = torch.cat(
        [
            batch["joints"],
            pos,
            frames.rotation_6d(rot),
            local[..., :2],
            torch.sin(local[..., 2:3]),
            torch.cos(local[..., 2:3]),
            se2_pose_features(pose, batch["goal"]),
            batch["contacts"],
            batch["forces"],
        ],
        dim=-1,
    )
    g = frames.planar_in_frame(batch["goal"], ref)  # (B, 3)
    goal = torch.stack([g[:, 0], g[:, 1], torch.sin(g[:, 2]), torch.cos(g[:, 2])], dim=-1)
    euler = frames.matrix_to_euler(rot[:, -1])
    last = torch.cat([batch["joints"][:, -1], pos[:, -1], euler], dim=-1)
    return hist, goal, last


def future_offsets(
    config: DexMoveConfig, batch: Mapping[str, torch.Tensor], last: torch.Tensor
) -> torch.Tensor:
    """The generated quantity of a batch: its future hand states as offsets from the last
    history state ``last`` (B, Ds), in the policy's frame.  # (B, Tf, Ds)"""
    wrist = batch["future_wrist"]
    if config.object_frame:
        ref = batch["object_pose"][:, -1:]  # (B, 1, 3)
        pos, rot = frames.wrist_in_frame(wrist, ref, _origin(config))
        if config.wrist_rotation == "world":
            turn = rot @ frames.euler_to_matrix(last[:, -3:])[:, None].transpose(-1, -2)
            joints = batch["future_joints"] - last[:, None, : config.n_joints]
            moved = pos - last[:, None, -6:-3]
            return torch.cat([joints, moved, frames.rotation_log(turn)], dim=-1)
        wrist = torch.cat([pos, frames.matrix_to_euler(rot)], dim=-1)
    future = torch.cat([batch["future_joints"], wrist], dim=-1)
    offsets = future - last[:, None]  # (B, Tf, Ds)
    # wrist roll, pitch, yaw offsets across the +-pi seam are small turns, not 2 pi jumps
    angles = wrap_angle(offsets[..., -3:])
    return torch.cat([offsets[..., :-3], angles], dim=-1)


def future_states(
    config: DexMoveConfig,
    batch: Mapping[str, torch.Tensor],
    offsets: torch.Tensor,
    last: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Finger joints (B, Tf, n_joints) and world wrist poses (B, Tf, 6) of denormalized
    ``offsets`` (B, Tf, Ds) from the last history state ``last`` (the inverse of
    :func:`future_offsets`)."""
    c = config
    if c.object_frame and c.wrist_rotation == "world":  # turn the last orientation
        turn = frames.rotation_exp(offsets[..., -3:])
        rot = turn @ frames.euler_to_matrix(last[:, -3:])[:, None]
        states = torch.cat(
            [offsets[..., :-3] + last[:, None, :-3], frames.matrix_to_euler(rot)], dim=-1
        )
    else:
        states = offsets + last[:, None]
    joints, wrist = states[..., : c.n_joints], states[..., c.n_joints :]
    if c.object_frame:
        ref = batch["object_pose"][:, -1:]  # (B, 1, 3)
        near = batch["wrist"][:, -1:, 3:]
        wrist = frames.wrist_from_frame(wrist[..., :3], wrist[..., 3:], ref, _origin(c), near)
    return joints, wrist
