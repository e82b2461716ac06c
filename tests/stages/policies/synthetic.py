"""Tiny configs and synthetic, learnable arrays for the policy-network tests (not a test module)."""

from __future__ import annotations

import numpy as np

from stages.policies import ContactPolicyConfig, DexMoveConfig, TaFoNetConfig


def marker_layout(n: int = 33, radius: float = 0.008) -> np.ndarray:
    """Markers on a sunflower spiral inside a pad of ``radius`` [m].  # (n, 2)"""
    k = np.arange(n) + 0.5
    r = radius * np.sqrt(k / n)
    a = k * np.pi * (3.0 - np.sqrt(5.0))
    return np.stack([r * np.cos(a), r * np.sin(a)], axis=-1).astype(np.float32)


def tiny_tafonet_config(**kw) -> TaFoNetConfig:
    base = dict(
        history=4, future=3, d_model=16, n_heads=2, spatial_dim=8, spatial_heads=2, fusion_layers=1
    )
    return TaFoNetConfig(**{**base, **kw})


def tiny_dexmove_config(**kw) -> DexMoveConfig:
    base = dict(
        n_joints=16,
        history=4,
        future=3,
        d_model=16,
        n_heads=2,
        encoder_layers=1,
        decoder_layers=1,
        sampler_steps=4,
        wrist_rotation="euler",
        history_noise=0.0,
    )
    return DexMoveConfig(**{**base, **kw})


def tiny_contact_config(**kw) -> ContactPolicyConfig:
    base = dict(
        n_points=32,
        n_joints=16,
        point_width=16,
        d_model=32,
        n_blocks=2,
        anchor="none",
        frame="table",
    )
    return ContactPolicyConfig(**{**base, **kw})


def tafonet_arrays(n: int, history: int, future: int, seed: int = 0) -> dict[str, np.ndarray]:
    """Windows of periodic pressing: per-finger force waves and the tactile fields they make."""
    rng = np.random.default_rng(seed)
    w = history + future
    pos = marker_layout()
    t = np.arange(w)[None, :, None]
    phase = rng.uniform(0, 2 * np.pi, (n, 1, 5))
    freq = rng.uniform(0.3, 0.8, (n, 1, 5))
    forces = (0.002 * np.clip(np.sin(freq * t + phase), 0, None)).astype(np.float32)  # (n, w, 5)
    center = rng.uniform(-0.004, 0.004, (n, 1, 5, 1, 2))
    bump = np.exp(-np.sum((pos[None, None, None] - center) ** 2, -1) / (2 * 0.003**2))
    depth = forces[..., None] * bump  # (n, w, 5, 33)
    shear = 0.3 * depth[..., None] * rng.normal(size=(n, 1, 5, 1, 2))
    contact = (depth > 1e-4).astype(np.float32)
    tactile = np.concatenate([depth[..., None], shear, contact[..., None]], -1)
    yaw = rng.uniform(-np.pi, np.pi, (n, 1))
    pose = np.stack(
        [
            0.01 * np.arange(history) + rng.normal(size=(n, 1)) * 0.1,
            np.zeros((n, history)) + rng.normal(size=(n, 1)) * 0.1,
            np.repeat(yaw, history, axis=1),
        ],
        -1,
    )
    goal = pose[:, -1] + rng.normal(size=(n, 3)) * [0.05, 0.05, 0.5]
    return {
        "tactile": tactile.astype(np.float32),
        "forces": forces,
        "object_pose": pose.astype(np.float32),
        "goal": goal.astype(np.float32),
    }


def dexmove_arrays(
    n: int, config: DexMoveConfig, seed: int = 0, turn: float = 0.0
) -> dict[str, np.ndarray]:
    """Hand states moving with constant per-sample velocity plus a goal-directed wrist drift
    (and, with ``turn``, wrist hinge angles drifting at per-sample rates of that scale [rad
    per frame])."""
    rng = np.random.default_rng(seed)
    h, tf, nj, f = config.history, config.future, config.n_joints, config.n_fingers
    t = np.arange(h + tf, dtype=np.float64)[None, :, None]
    q0 = rng.normal(size=(n, 1, nj)) * 0.3
    dq = rng.normal(size=(n, 1, nj)) * 0.02
    q = q0 + dq * t
    obj = np.concatenate([rng.normal(size=(n, 1, 2)) * 0.1, rng.uniform(-3, 3, (n, 1, 1))], -1)
    goal = obj[:, 0] + rng.normal(size=(n, 3)) * [0.05, 0.05, 0.3]
    vel = 0.002 * (goal[:, None, :2] - obj[:, :, :2]) / 0.05
    wrist_xy = obj[:, :, :2] + vel * t
    wrist = np.concatenate(
        [
            wrist_xy,
            np.full((n, h + tf, 1), 0.05),
            np.zeros((n, h + tf, 3)) + rng.normal(size=(n, 1, 3)) * 0.1,
        ],
        -1,
    )
    if turn:
        wrist[..., 3:] += rng.normal(size=(n, 1, 3)) * turn * t
    obj_traj = np.repeat(obj, h, axis=1)
    obj_traj[..., :2] += vel[:, :, :2] * t[:, :h]
    forces = np.abs(rng.normal(size=(n, h + tf, f))) * 0.001
    return {
        "joints": q[:, :h],
        "wrist": wrist[:, :h],
        "object_pose": obj_traj,
        "contacts": (forces[:, :h] > 0.0005).astype(np.float64),
        "forces": forces[:, :h],
        "goal": goal,
        "desired_forces": forces[:, h:],
        "future_joints": q[:, h:],
        "future_wrist": wrist[:, h:],
    }


def contact_arrays(n: int, config: ContactPolicyConfig, seed: int = 0) -> dict[str, np.ndarray]:
    """Boxes of random size; the hand sits above the box top, fingers opened by box width."""
    rng = np.random.default_rng(seed)
    size = rng.uniform(0.02, 0.06, (n, 1, 3))
    points = rng.uniform(-1, 1, (n, config.n_points, 3)) * size
    goal = rng.normal(size=(n, 3)) * [0.1, 0.1, 1.0]
    wrist = np.concatenate([np.zeros((n, 2)), size[:, 0, 2:] + 0.03, np.zeros((n, 3))], -1)
    joints = np.repeat(size[:, 0, :1] * 10.0, config.n_joints, axis=1)
    hand = np.concatenate([wrist, joints], -1) + rng.normal(size=(n, config.hand_dim)) * 0.01
    return {"points": points, "goal": goal, "hand": hand}
