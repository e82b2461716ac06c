"""DexMove's learned planners and the open-loop baseline, as rollout planners.

:func:`make_planner` builds the planner of one evaluated method (``closed_loop`` and its
ablations, ``wrist_only``, ``heuristic_force``, ``open_loop``; :data:`METHOD_MODELS` names the
trained models each needs). The evaluate stage runs them on held-out objects; the train
stage's DAgger rollouts run the same DexMove planner on training objects, so both stages
share this code (and its code version) through ``stages.relocation``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import NamedTuple

import numpy as np
import torch

from stages.policies import DexMovePolicy, PolicyModel, TaFoNet
from stages.relocation.geometry import goal_in_start_frame
from stages.relocation.harness import Chunk, EvaluationError, Planner

__all__ = ["METHOD_MODELS", "Library", "library_from_sequences", "make_planner"]

METHOD_MODELS = {
    "closed_loop": ("dexmove", "tafonet"),
    "no_cross_finger": ("dexmove", "tafonet_no_cross"),
    "no_shear": ("dexmove", "tafonet_no_shear"),
    "heuristic_force": ("dexmove",),
    "wrist_only": ("dexmove", "tafonet"),
    "open_loop": (),
    "oracle_placement": ("dexmove", "tafonet"),
    "scripted": (),
}
"""Trained models each method needs besides the contact policy."""


class Library(NamedTuple):
    """Synthesized training trajectories for the open-loop baseline."""

    goals: np.ndarray  # (E, 3) goal relative to the start, start frame
    wrist: list[np.ndarray]  # E arrays (T, 6)
    joints: list[np.ndarray]  # E arrays (T, J)


def _stack(history: list[dict[str, np.ndarray]], key: str, n: int) -> np.ndarray:
    """The last ``n`` frames of ``key``, padded at the front with the first frame."""
    frames = history[-n:]
    frames = [frames[0]] * (n - len(frames)) + frames
    return np.stack([f[key] for f in frames]).astype(np.float32)


class _DexMovePlanner:
    def __init__(
        self,
        dexmove: DexMovePolicy,
        tafonet: TaFoNet | None,
        force_rule: float | None,
        lock_fingers: np.ndarray | None,
        generator: torch.Generator,
        command_history: bool = True,
        temperature: float = 1.0,
    ):
        self.dexmove, self.tafonet = dexmove, tafonet
        self.temperature = temperature
        self.force_rule, self.lock = force_rule, lock_fingers
        self.gen = generator
        self.h, self.tf = dexmove.config.history, dexmove.config.future
        self.command_history = command_history
        self.chunks: list[tuple[int, Chunk]] = []  # (frame it was planned at, chunk)

    def _commanded(self, history: list[dict[str, np.ndarray]]) -> list[dict[str, np.ndarray]]:
        """The history with the hand state replaced by the commanded one: frame k >= 1 holds
        the target executed at frame k - 1 (frame 0: the measured placement)."""
        out = [history[0]]
        for k in range(1, len(history)):
            start, chunk = next((s, c) for s, c in reversed(self.chunks) if s <= k - 1)
            i = min(k - 1 - start, len(chunk.joints) - 1)
            frame = dict(history[k])
            frame["observation.finger_joints"] = chunk.joints[i]
            frame["observation.wrist"] = chunk.wrist[i]
            out.append(frame)
        return out

    def __call__(self, history: list[dict[str, np.ndarray]], goal: np.ndarray) -> Chunk:
        chunk = self._plan(self._commanded(history) if self.command_history else history, goal)
        self.chunks.append((len(history) - 1, chunk))
        return chunk

    def _plan(self, history: list[dict[str, np.ndarray]], goal: np.ndarray) -> Chunk:
        h = self.h
        t = {
            "joints": _stack(history, "observation.finger_joints", h),
            "wrist": _stack(history, "observation.wrist", h),
            "object_pose": _stack(history, "observation.object_pose_planar", h),
            "contacts": _stack(history, "observation.contact", h),
            "forces": _stack(history, "observation.force", h),
        }
        batch = {k: torch.from_numpy(v)[None] for k, v in t.items()}
        batch["goal"] = torch.as_tensor(goal, dtype=torch.float32)[None]
        if self.tafonet is not None:
            tactile = torch.from_numpy(_stack(history, "observation.tactile", h))[None]
            pred = self.tafonet.predict(tactile, batch["object_pose"], batch["goal"])
            batch["desired_forces"] = pred.forces
        else:
            flags = torch.from_numpy(t["contacts"][-1])
            batch["desired_forces"] = (self.force_rule * flags).expand(1, self.tf, -1).clone()
        action = self.dexmove.sample(batch, generator=self.gen, temperature=self.temperature)
        joints = action.joints[0].numpy().astype(np.float64)
        if self.lock is not None:
            joints = np.repeat(self.lock[None], len(joints), axis=0)
        return Chunk(joints, action.wrist[0].numpy().astype(np.float64))


class _OpenLoopPlanner:
    def __init__(self, library: Library, goal_rel: np.ndarray, yaw_weight: float = 0.05):
        d = library.goals - goal_rel
        d[:, 2] = np.angle(np.exp(1j * d[:, 2])) * yaw_weight  # [rad] -> [m]-like
        self.episode = int(np.argmin(np.linalg.norm(d, axis=1)))
        self.wrist = library.wrist[self.episode]
        self.joints = library.joints[self.episode]
        self.origin: tuple[np.ndarray, np.ndarray] | None = None

    def __call__(self, history: list[dict[str, np.ndarray]], goal: np.ndarray) -> Chunk:
        if self.origin is None:  # offsets are applied to the placed hand, never to feedback
            self.origin = (history[0]["observation.wrist"], history[0]["observation.finger_joints"])
        n = len(self.wrist)
        # frame t of the rollout (history holds frames 0..t) targets episode frame t + 1
        idx = np.clip(np.arange(len(history), len(history) + n), 0, n - 1)
        wrist = self.origin[0] + self.wrist[idx] - self.wrist[0]
        joints = self.origin[1] + self.joints[idx] - self.joints[0]
        return Chunk(joints, wrist)


def make_planner(
    method: str,
    models: Mapping[str, PolicyModel],
    library: Library,
    goal_rel: np.ndarray,
    placed_joints: np.ndarray,
    force_rule: float,
    generator: torch.Generator,
    command_history: bool = True,
    temperature: float = 1.0,
) -> Planner:
    """The planner of ``method`` for one rollout.

    With ``command_history`` DexMove's planners condition on the commanded hand states (the
    targets the position controllers track; the training data's hand states are kinematic
    labels too) instead of the measured, lagging ones; object pose, contacts, forces and
    tactile stay live measurements. ``temperature`` scales DexMove's sampler noise.
    """
    if method == "open_loop":
        return _OpenLoopPlanner(library, goal_rel)
    if method not in METHOD_MODELS:
        raise EvaluationError(f"unknown method {method!r}; valid methods: {list(METHOD_MODELS)}")
    dexmove = models["dexmove"]
    tafonet = {
        "closed_loop": "tafonet",
        "oracle_placement": "tafonet",
        "wrist_only": "tafonet",
        "no_cross_finger": "tafonet_no_cross",
        "no_shear": "tafonet_no_shear",
    }.get(method)
    lock = placed_joints if method == "wrist_only" else None
    return _DexMovePlanner(
        dexmove,  # type: ignore[arg-type]
        models[tafonet] if tafonet else None,  # type: ignore[arg-type]
        force_rule,
        lock,
        generator,
        command_history,
        temperature,
    )


def library_from_sequences(frames: Mapping[str, np.ndarray], lengths: Sequence[int]) -> Library:
    """The open-loop library from training episodes' frames (flat) and lengths."""
    starts = np.cumsum(lengths) - np.asarray(lengths)
    goals, wrist, joints = [], [], []
    for s, n in zip(starts, lengths, strict=True):
        sl = slice(int(s), int(s + n))
        p = frames["observation.object_pose_planar"][sl]
        goals.append(goal_in_start_frame(p[0], frames["observation.goal_pose"][sl][0])[0])
        wrist.append(np.asarray(frames["observation.wrist"][sl], dtype=np.float64))
        joints.append(np.asarray(frames["observation.finger_joints"][sl], dtype=np.float64))
    return Library(np.asarray(goals), wrist, joints)
