"""One work item of the contacts stage: sample, solve, repair and check a chunk of samples.

Sample ``i`` of (object, mode) has the global ``config_id = base + i`` and draws from
``item_rng(cfg.seed, config_id)``; the IK of a chunk is batched, but every configuration's
result depends only on its own sample (the batched solver's rows are bit for bit independent of
the batch they are solved in, see tests/stages/ik/test_batch_independence.py), so the chunking
never changes the output. The grasp modes' fits are solved in batches shared by the chunk's
samples too (:mod:`stages.contacts.grasp_sampler`).
"""

from __future__ import annotations

import time
from collections import Counter
from functools import lru_cache
from pathlib import Path
from typing import NamedTuple

import mujoco
import numpy as np

from pipeline.registry import item_rng
from stages.contacts.acceptance import Acceptor
from stages.contacts.config import GRASP_MODES, ContactsConfig
from stages.contacts.draw import sample_targets
from stages.contacts.grasp_sampler import sample_grasps
from stages.contacts.repair import repair
from stages.contacts.solve import solve_samples
from stages.sim.scene_config import scene_from_config
from stages.sim.surface import ObjectSurface

__all__ = ["ChunkResult", "WorkItem", "object_context", "run_chunk"]

_GRASP_MAX_STEP = 0.02  # grasps wrap: trust-region steps (grasp_repair_iters of them)
_REPAIRABLE = {"self_collision", "table_penetration", "pad_too_deep", "object_penetration"}


class WorkItem(NamedTuple):
    """Samples ``[start, stop)`` of one (object, mode); ``base`` is the config_id of sample 0."""

    object_id: str
    object_xml: str
    mode: str
    start: int
    stop: int
    base: int


class ChunkResult(NamedTuple):
    """Accepted rows (column -> array), rejections by reason and timing of one chunk."""

    rows: dict[str, np.ndarray]
    rejected: dict[str, int]
    seconds: float


@lru_cache(maxsize=4)
def object_context(cfg: ContactsConfig, object_xml: str):
    """Scene, surface and acceptor of one object (cached per worker process)."""
    scene = scene_from_config(cfg, Path(object_xml))
    surface = ObjectSurface(object_xml)
    return scene, surface, Acceptor(cfg, scene, surface)


def run_chunk(
    cfg: ContactsConfig, item: WorkItem, solver: str | None = None, reference: bool = False
) -> ChunkResult:
    """Process one chunk (see the module docstring). ``reference``: the reference path of
    the grasp sampler and the collision queries (same result, slower; for benchmarks and
    tests)."""
    t0 = time.perf_counter()
    scene, surface, acc = object_context(cfg, item.object_xml)
    if reference:
        surface = ObjectSurface(item.object_xml)
        surface.prune = False
        acc = Acceptor(cfg, scene, surface, reference=True)
    ids = np.arange(item.start, item.stop) + item.base
    rngs = [item_rng(cfg.seed, int(i)) for i in ids]
    if item.mode in GRASP_MODES:  # the chunk's grasp fits share batched IK solves
        samples = sample_grasps(
            cfg, item.mode, scene, surface, rngs, acc.blocked, acc, cfg.tries(item.mode), reference
        )
    else:
        samples = [sample_targets(cfg, item.mode, scene, surface, r, acc.blocked) for r in rngs]
    mode_cfg = cfg.for_mode(item.mode)
    sol = solve_samples(mode_cfg, samples, solver)  # one batch; rows are bit-independent
    rejected: Counter[str] = Counter()
    keep: list[tuple] = []
    data = mujoco.MjData(scene.model)
    grasp = item.mode in GRASP_MODES
    iters = cfg.grasp_repair_iters if grasp else cfg.repair_iters
    max_step = _GRASP_MAX_STEP if grasp else None
    for b, s in enumerate(samples):
        wrist, q, extra = sol.wrist[b], sol.q[b], 0
        reason, info = acc.check(item.mode, wrist, q, s.contact, s.normal)
        if reason in _REPAIRABLE and iters > 0:
            wrist, q, extra = repair(
                acc, mode_cfg, wrist, q, s.contact, s.target, s.normal, max_step, iters
            )
            reason, info = acc.check(item.mode, wrist, q, s.contact, s.normal)
        if reason is not None:
            rejected[reason] += 1
            continue
        action = scene.pose_ctrl(data, q, wrist)
        quality = acc.quality(info, s.contact)
        keep.append(
            (int(ids[b]), s, action, q, info, sol.residual[b], sol.iterations[b] + extra, quality)
        )
    n_f, n_j = len(scene.hand.fingers), len(scene.hand.finger_joints)
    rows = {
        "config_id": np.array([k[0] for k in keep], dtype=np.int64),
        "object_id": np.array([item.object_id] * len(keep), dtype=object),
        "mode": np.array([item.mode] * len(keep), dtype=object),
        "hand_q": np.array([k[2] for k in keep]).reshape(len(keep), scene.hand.n_action),
        "finger_q": np.array([k[3] for k in keep]).reshape(len(keep), n_j),
        "object_pose": np.tile(scene.object_rest_pose, (len(keep), 1)),
        "in_contact": np.array([k[1].contact for k in keep], dtype=bool).reshape(-1, n_f),
        "contact_point_obj": np.array([k[4].point for k in keep]).reshape(-1, n_f, 3),
        "contact_normal_obj": np.array([k[4].normal for k in keep]).reshape(-1, n_f, 3),
        "surface_distance": np.array([k[4].distance for k in keep]).reshape(-1, n_f),
        "pad_uv": np.array([k[4].pad_uv for k in keep]).reshape(-1, n_f, 2),
        "residual": np.array([k[5] for k in keep], dtype=np.float64),
        "iterations": np.array([k[6] for k in keep], dtype=np.int32),
        "max_depth": np.array([k[4].depth for k in keep], dtype=np.float64),
        "closure_quality": np.array([k[7] for k in keep], dtype=np.float64),
    }
    return ChunkResult(rows, dict(sorted(rejected.items())), time.perf_counter() - t0)
