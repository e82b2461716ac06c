"""Rollouts of a frozen Task-A base policy into held states.

An attempt resets the skill's environment (the primitives stage's :func:`make_env`, with the
primitives artifact's settings) from a start drawn by :func:`rollout_rng` and runs the frozen
policy (:func:`policy_episode`) until the skill's success has lasted ``hold_steps`` control
steps or the episode times out. A successful end state is captured (the full MuJoCo state,
:func:`stages.held.states.capture_state`) with its **reference**: the policy's last commanded
action clipped into the action range, i.e. the targets the position servos hold
(``scene.set_action(data, reference)`` gives the state's ``ctrl``), as held_states stores the
final targets of its scripted grasps. The state then runs held_states' disturbance test
(:func:`stages.held.disturbance.disturbance_test`, the held_states artifact's parameters) and
is stored when it passes.

Random streams: attempt ``i`` of a skill starts from :func:`rollout_rng` (seed, skill, i), a
PCG64 stream keyed ``[seed, crc32(skill), HELD_STREAM, i]``. The primitives stage keys its
episodes ``[seed, crc32(skill), stream, i]`` with streams 0 (demonstrations), 1 (their
noise) and 2 (evaluation), so these starts are none of its demonstration or evaluation starts,
whatever the two seeds. The streams depend on neither shard nor worker counts.
"""

from __future__ import annotations

import functools
import time
import zlib
from pathlib import Path
from typing import Any, NamedTuple

import mujoco
import numpy as np
import torch

from pipeline.registry import item_rng
from stages.held.disturbance import DIRECTION_NAMES, disturbance_test
from stages.held.fingers import finger_forces, object_pose
from stages.held.scene import fresh_scene, scene_tools
from stages.held.states import capture_state, restore_state
from stages.primitives.reader import SkillItem, load_base_policy, make_env, policy_episode

__all__ = [
    "HELD_STREAM",
    "PolicyItem",
    "end_reference",
    "rollout_rng",
    "run_rollouts",
]

HELD_STREAM = zlib.crc32(b"held_policy")
"""The stream id of the rollouts' starts (primitives uses 0, 1, 2)."""


def rollout_rng(seed: int, skill: str, attempt: int) -> np.random.Generator:
    """The generator of one attempt's start (PCG64 over seed, the skill name's CRC-32,
    :data:`HELD_STREAM`, attempt index)."""
    key = [int(seed), zlib.crc32(skill.encode()), HELD_STREAM, int(attempt)]
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(key)))


class PolicyItem(NamedTuple):
    """A chunk of policy rollouts of one skill.

    Attributes:
        skill: Task-A skill name.
        object_id: the object held.
        object_dir: its decompose directory.
        scene_cfg: the contacts stage's scene config.
        primitives_cfg: the primitives artifact's config (environment settings, threads).
        primitives_dirs: the primitives artifact's shard directories (the frozen policies).
        references: the held_states library's references of the skill (the environment
            needs them for its expert; the policy never reads them).  # (n, n_action)
        first_attempt: skill-local index of the first rollout.
        count: rollouts in the chunk.
        global_base: global index of the first rollout (seeds of the re-check).
    """

    skill: str
    object_id: str
    object_dir: str
    scene_cfg: Any
    primitives_cfg: Any
    primitives_dirs: tuple[str, ...]
    references: np.ndarray
    first_attempt: int
    count: int
    global_base: int


@functools.lru_cache(maxsize=8)
def _policy(dirs: tuple[str, ...], skill: str):
    return load_base_policy([Path(d) for d in dirs], skill)


def end_reference(env, executed: np.ndarray) -> np.ndarray:
    """The reference of an end state: the last commanded action as the environment applied
    it (clipped into the action range).  # (n_action,)"""
    return np.clip(np.asarray(executed[-1], dtype=np.float64), env.lo, env.hi)


def make_item_env(item: PolicyItem):
    """The skill's environment with the primitives artifact's settings."""
    skill_item = SkillItem(item.skill, item.scene_cfg, item.object_dir, item.references)
    return make_env(item.primitives_cfg, skill_item)


def run_rollouts(item: PolicyItem, held_cfg, seed: int, recheck: bool):
    """Run a chunk of policy rollouts.

    Args:
        item: the chunk.
        held_cfg: the held_states artifact's config (``disturbance``, ``phases.contact_force``).
        seed: the held_policy seed.
        recheck: also re-run each stored state's test in a fresh model with a jittered push.

    Returns:
        (attempt rows, stored-state rows, CPU seconds): one row per rollout and one per stored
        state (the arrays of :data:`stages.held.states.ARRAY_FIELDS` and its fingerprint).
    """
    t0 = time.process_time()
    torch.set_num_threads(item.primitives_cfg.threads)
    policy = _policy(item.primitives_dirs, item.skill)
    env = make_item_env(item)
    scene, fmap, fingerprint = scene_tools(item.scene_cfg, env.object_xml)
    scratch = mujoco.MjData(scene.model)
    fresh = None
    rows, stored = [], []
    for k in range(item.count):
        attempt = item.first_attempt + k
        episode = policy_episode(env, policy, rollout_rng(seed, item.skill, attempt))
        row = {
            "skill": item.skill,
            "object_id": item.object_id,
            "config_id": attempt,
            "grasp_source": "policy",
            "attempt": attempt,
            "policy_success": bool(episode.success),
            "steps": int(episode.steps),
            "reason": "" if episode.success else f"policy_{episode.failure_reason}",
            "stored": False,
            "recheck_passed": False,
            "max_translation": float("nan"),
            "max_rotation_deg": float("nan"),
        }
        if episode.success:
            state = capture_state(scene.model, env.data)
            test = disturbance_test(scene, scratch, state, held_cfg.disturbance)
            row["max_translation"] = float(test.translation.max())
            row["max_rotation_deg"] = float(np.rad2deg(test.rotation.max()))
            if not test.passed:
                row["reason"] = f"disturbance_{DIRECTION_NAMES[test.failed_direction]}"
            else:
                row["stored"] = True
                if recheck:
                    if fresh is None:
                        fresh = fresh_scene(item.scene_cfg, env.object_xml)
                    restore_state(fresh.model, mujoco.MjData(fresh.model), state, fingerprint)
                    rng = item_rng(seed, item.global_base + k)
                    jitter = held_cfg.disturbance.recheck_jitter
                    scale = 1.0 + jitter * rng.uniform(-1.0, 1.0)
                    again = disturbance_test(
                        fresh, mujoco.MjData(fresh.model), state, held_cfg.disturbance, scale
                    )
                    row["recheck_passed"] = bool(again.passed)
                forces = finger_forces(scene, env.data, fmap)
                stored.append(
                    {
                        "state": state,
                        "reference": end_reference(env, episode.executed),
                        "finger_q": env.data.qpos[scene.finger_qpos_adr].copy(),
                        "object_pose": object_pose(scene, env.data),
                        "in_contact": forces > held_cfg.phases.contact_force,
                        "finger_force": forces,
                        "translation": test.translation,
                        "rotation": test.rotation,
                        "config_id": attempt,
                        "fingerprint": fingerprint,
                    }
                )
        rows.append(row)
    return rows, stored, time.process_time() - t0
