"""Closed-loop demonstrations for DexMove-Policy: the scripted privileged controller on the
training objects, recorded in the evaluation harness.

The synthesized episodes are single open-loop pushes (``synthesize.distance`` of wrist travel,
half a second at the default profile); a policy trained on them alone never sees what follows
a push that fell short, turned the object too far or lost contact, which is exactly where a
closed-loop rollout ends up. These demonstrations fill that gap DAgger-style with an expert:
the scripted controller relocates each *training* object (never a held-out one) to goals
drawn like the evaluation's (:func:`~stages.relocation.harness.sample_goal`, every yaw bin,
friction A only so that B stays unseen), with live feedback, from its contact configurations
(:func:`~stages.relocation.scripted.scripted_controller`: the caging pinch of a grasp-mode
configuration where the object has one, else a push-mode push). Only successful rollouts are
kept, up to their success frame. TaFo-Net and its ablations train on them too
(``train.tafonet.demos``): trained on the synthesized pushes alone, TaFo-Net forecast push-level
forces for a pinch, and DexMove-Policy, conditioned on that forecast, hardly closed its fingers.
:func:`~stages.train.expert.expert_placements` gives the contact-building policy the expert's
pinch placements of the same objects.

The hand states of a demonstration are the *commanded* ones (frame k >= 1 holds the target
executed at frame k - 1; frame 0 the measured placement): the synthesized episodes' hand states
are kinematic labels too, and the evaluation planners condition on commanded states.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import SimpleNamespace
from typing import Any, NamedTuple

import numpy as np

from stages.decompose.reader import object_dirs
from stages.relocation.harness import Simulation
from stages.sim.scene_config import scene_from_config
from stages.synthesize.reader import SynthesizeConfig, push_configs
from stages.train.data import SEQ_FEATURES, SequenceArrays, window_indices
from stages.train.demo_rollouts import (
    DemoSettings,
    commanded_frames,
    fitted_placement,
    object_rollouts,
)
from stages.train.reader import grasp_configs, held_out

__all__ = [
    "DemoSettings",
    "Demos",
    "commanded_frames",
    "demos_key",
    "dexmove_demos",
    "fitted_placement",
    "load_demos",
    "merge_demos",
    "pack_demos",
    "save_demos",
    "scripted_demos",
]


class Demos(NamedTuple):
    """Recorded demonstrations, flat frames in the synthesize feature names."""

    frames: dict[str, np.ndarray]  # feature -> (N_frames, ...)
    lengths: np.ndarray  # (E,) frames per demonstration
    tried: int  # rollouts run (kept ones are ``len(lengths)``)
    first: np.ndarray | None = None  # (E,) first frame a window may be current at (None: 0)


def scripted_demos(
    objects: Mapping[str, Path],
    contacts_cfg,
    contacts_dirs: Sequence[Path],
    synth_cfg: SynthesizeConfig,
    heldout: Sequence[str],
    settings: DemoSettings,
) -> Demos:
    """Successful scripted relocations of every object not in ``heldout``.

    With ``settings.fitted_every`` = n > 0, every n-th pinch rollout of an object starts
    instead from a placement made the way the evaluation makes the learned one
    (:func:`fitted_placement`): the starting pinch (``settings.start_grasps``) turned and
    shifted at random, then refitted onto the surface by the contact-building method's pinch
    fitter, so DexMove-Policy also learns to close and carry from the fitter's pinches (pads a
    standoff off the wall, other fingers where the sample left them), not only from the
    contacts artifact's.

    Args:
        objects: object id -> decompose object directory (with object.xml).
        contacts_cfg: the contacts stage config (scene, table friction A).
        contacts_dirs: contacts shard directories (the push-mode configurations).
        synth_cfg: the synthesize config (frame rate, contact tolerance).
        heldout: object ids never used.
        settings: rollouts per object, their seed, limits and starts (:class:`DemoSettings`).

    Returns:
        The kept demonstrations.
    """
    every = push_configs(
        {"contacts": SimpleNamespace(shard_dirs=list(contacts_dirs))},
        SynthesizeConfig(configs_per_object=0),
    )
    grasps = grasp_configs(contacts_dirs)
    frames: dict[str, list[np.ndarray]] = {k: [] for k in SEQ_FEATURES}
    lengths, tried = [], 0
    for obj in sorted(objects):
        configs = [c for c in every if c.object_id == obj]
        grasp = [c for c in grasps if c.object_id == obj]
        if obj in heldout or not (configs or grasp) or settings.per_object == 0:
            continue
        scene = scene_from_config(contacts_cfg, objects[obj] / "object.xml")
        sim = Simulation(scene, synth_cfg.fps, synth_cfg.contact_tolerance)
        xml = objects[obj] / "object.xml"
        for result in object_rollouts(sim, xml, obj, configs, grasp, settings):
            tried += 1
            if not result.success:
                continue
            rec = commanded_frames(result.frames)
            for key in SEQ_FEATURES:
                frames[key].append(np.asarray(rec[key]))
            lengths.append(len(result.frames["action"]))
    return pack_demos(frames, lengths, tried)


def pack_demos(
    frames: Mapping[str, list[np.ndarray]],
    lengths: Sequence[int],
    tried: int,
    first: Sequence[int] | None = None,
) -> Demos:
    """Recorded rollouts (per feature, one frame array per rollout) as :class:`Demos`."""
    f0 = None if first is None else np.asarray(first, np.int64)
    if not lengths:
        empty = {k: np.zeros((0,)) for k in SEQ_FEATURES}
        return Demos(empty, np.zeros(0, np.int64), tried, f0)
    out = {k: np.concatenate(v).astype(np.float32) for k, v in frames.items()}
    out["observation.contact"] = out["observation.contact"].astype(np.uint8)
    return Demos(out, np.asarray(lengths, np.int64), tried, f0)


def save_demos(path: Path, demos: Demos) -> None:
    """Store ``demos`` as ``path`` (.npz), atomically."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.stem}.{os.getpid()}.tmp.npz")
    arrays = {f"f:{k}": v for k, v in demos.frames.items()}
    if demos.first is not None:
        arrays["first"] = demos.first
    np.savez(tmp, lengths=demos.lengths, tried=np.int64(demos.tried), **arrays)
    os.replace(tmp, path)


def load_demos(path: Path) -> Demos:
    """:class:`Demos` stored by :func:`save_demos`."""
    with np.load(path) as z:
        frames = {k[2:]: z[k] for k in z.files if k.startswith("f:")}
        first = z["first"] if "first" in z.files else None
        return Demos(frames, z["lengths"], int(z["tried"]), first)


def merge_demos(seq, demos: Demos, history: int, future: int):
    """``seq`` (:class:`~stages.train.data.SequenceArrays`) with the demonstrations' frames
    and windows appended (their episode index is -1); with ``demos.first``, only the windows
    whose current frame is at or after it (the earlier frames are history only)."""
    if len(demos.lengths) == 0:
        return seq
    n0 = len(next(iter(seq.frames.values())))
    frames = {
        k: np.concatenate([v, demos.frames[k].astype(v.dtype)]) for k, v in seq.frames.items()
    }
    w, ep = window_indices(demos.lengths, history, future)
    if demos.first is not None:  # windows whose future is another controller's are dropped
        starts = np.cumsum(demos.lengths) - demos.lengths
        current = w[:, history - 1] - starts[ep]
        w = w[current >= np.asarray(demos.first)[ep]]
    return SequenceArrays(
        frames,
        np.concatenate([seq.windows, w + n0]),
        np.concatenate([seq.episode, np.full(len(w), -1, np.int64)]),
    )


def demos_key(cfg, upstream: Mapping[str, Any]) -> str:
    """Key of the demonstrations: the params that shape them and the upstream artifact ids."""
    ids = [
        m.get("artifact_id")
        for dep in ("decompose", "contacts", "synthesize")
        for m in upstream[dep].manifests
    ]
    d = cfg.dexmove
    text = json.dumps(
        [
            ids,
            list(held_out(upstream)),
            d.demos_per_object,
            d.demo_max_time,
            d.demo_fitted_every,
            d.demo_grasps,
            cfg.seed,
        ],
        sort_keys=True,
    )
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def dexmove_demos(cfg, upstream: Mapping[str, Any], cache_dir: Path | None = None) -> Demos:
    """The scripted closed-loop demonstrations of ``cfg.dexmove`` (training objects only).

    With a ``cache_dir`` they are computed once and shared by the models that train on them
    (DexMove-Policy and TaFo-Net with its ablations, each in its own shard): stored as
    ``<cache_dir>/demos/<key>.npz`` (written atomically; the key covers every param and
    upstream artifact that shapes them). They are computed object by object
    (``<key>/<object>.npz``, each under a file lock), so shards training side by side share
    the work: each takes the objects nobody is computing, then waits for the rest. An object's
    rollouts depend on nothing but the object and (seed, rollout index), so the merged
    demonstrations equal one pass over every object.
    """
    objects = object_dirs(upstream["decompose"].shard_dirs)
    if cache_dir is None:
        return _compute_demos(cfg, upstream, objects)
    key = demos_key(cfg, upstream)
    path = Path(cache_dir) / "demos" / f"{key}.npz"
    if path.exists():
        return load_demos(path)
    parts = path.parent / key
    parts.mkdir(parents=True, exist_ok=True)
    held = held_out(upstream)
    names = [o for o in sorted(objects) if o not in held]
    pending = list(names)
    for wait in (False, True):  # first the free objects, then wait for the others' ones
        for obj in list(pending):
            with open(parts / f"{obj}.lock", "a") as lock:
                try:
                    fcntl.flock(lock, fcntl.LOCK_EX if wait else fcntl.LOCK_EX | fcntl.LOCK_NB)
                except BlockingIOError:
                    continue
                part = parts / f"{obj}.npz"
                if not part.exists():
                    save_demos(part, _compute_demos(cfg, upstream, {obj: objects[obj]}))
            pending.remove(obj)
    with open(path.with_suffix(".lock"), "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if path.exists():
            return load_demos(path)
        out = merge_demos_parts([load_demos(parts / f"{o}.npz") for o in names])
        save_demos(path, out)
        return out


def merge_demos_parts(parts: Sequence[Demos]) -> Demos:
    """Per-object demonstrations (in object order) as one :class:`Demos`."""
    tried = sum(int(p.tried) for p in parts)
    kept = [p for p in parts if len(p.lengths)]
    if not kept:
        return pack_demos({k: [] for k in SEQ_FEATURES}, [], tried)
    frames = {k: np.concatenate([p.frames[k] for p in kept]) for k in kept[0].frames}
    return Demos(frames, np.concatenate([p.lengths for p in kept]), tried)


def _compute_demos(cfg, upstream: Mapping[str, Any], objects: Mapping[str, Path]) -> Demos:
    return scripted_demos(
        objects,
        upstream["contacts"].config,
        upstream["contacts"].shard_dirs,
        upstream["synthesize"].config,
        held_out(upstream),
        DemoSettings(
            cfg.dexmove.demos_per_object,
            cfg.seed,
            cfg.dexmove.demo_max_time,
            fitted_every=cfg.dexmove.demo_fitted_every,
            start_grasps=cfg.dexmove.demo_grasps,
        ),
    )
