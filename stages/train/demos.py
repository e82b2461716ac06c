"""Closed-loop demonstrations for DexMove-Policy: the scripted privileged controller on the
training objects, recorded in the evaluation harness.

The synthesized episodes are single open-loop pushes (``synthesize.distance`` of wrist travel,
half a second at the default profile); a policy trained on them alone never sees what follows
a push that fell short, turned the object too far or lost contact, which is exactly where a
closed-loop rollout ends up. These demonstrations fill that gap DAgger-style with an expert:
:class:`~stages.relocation.scripted.ScriptedPlanner` relocates each *training* object (never a
held-out one) to goals drawn like the evaluation's (:func:`~stages.relocation.harness.sample_goal`,
every yaw bin, friction A only so that B stays unseen), with live feedback, from its
push-mode contact configurations. Only successful rollouts are kept, up to their success frame.

The hand states of a demonstration are the *commanded* ones (frame k >= 1 holds the target
executed at frame k - 1; frame 0 the measured placement): the synthesized episodes' hand states
are kinematic labels too, and the evaluation planners condition on commanded states.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from types import SimpleNamespace
from typing import NamedTuple

import numpy as np

from pipeline.registry import item_rng
from stages.contacts.config import scene_from_config
from stages.relocation.contact import planar_yaw
from stages.relocation.harness import Rollout, Simulation, Task, TaskSpec, sample_goal
from stages.relocation.scripted import ScriptedPlanner, scripted_placement
from stages.synthesize.config import SynthesizeConfig
from stages.synthesize.stage import push_configs
from stages.train.data import SEQ_FEATURES, SequenceArrays, window_indices

__all__ = ["Demos", "merge_demos", "scripted_demos"]


class Demos(NamedTuple):
    """Recorded demonstrations, flat frames in the synthesize feature names."""

    frames: dict[str, np.ndarray]  # feature -> (N_frames, ...)
    lengths: np.ndarray  # (E,) frames per demonstration
    tried: int  # rollouts run (kept ones are ``len(lengths)``)


def scripted_demos(
    objects: Mapping[str, Path],
    contacts_cfg,
    contacts_dirs: Sequence[Path],
    synth_cfg: SynthesizeConfig,
    heldout: Sequence[str],
    per_object: int,
    seed: int,
    max_time: float = 2.0,
    replan_every: int = 2,
) -> Demos:
    """Successful scripted relocations of every object not in ``heldout``.

    Args:
        objects: object id -> decompose object directory (with object.xml).
        contacts_cfg: the contacts stage config (scene, table friction A).
        contacts_dirs: contacts shard directories (the push-mode configurations).
        synth_cfg: the synthesize config (frame rate, contact tolerance).
        heldout: object ids never used.
        per_object: rollouts per object (goals cycle through the evaluation's yaw bins).
        seed: base seed; rollout k of an object draws its goal from (seed, k).
        max_time: rollout time limit [s].
        replan_every: frames per scripted chunk.

    Returns:
        The kept demonstrations.
    """
    ecfg = TaskSpec(max_time=max_time, replan_every=replan_every)
    every = push_configs(
        {"contacts": SimpleNamespace(shard_dirs=list(contacts_dirs))},
        SynthesizeConfig(configs_per_object=0),
    )
    frames: dict[str, list[np.ndarray]] = {k: [] for k in SEQ_FEATURES}
    lengths, tried = [], 0
    for obj in sorted(objects):
        configs = [c for c in every if c.object_id == obj]
        if obj in heldout or not configs or per_object == 0:
            continue
        scene = scene_from_config(contacts_cfg, objects[obj] / "object.xml")
        sim = Simulation(scene, synth_cfg.fps, synth_cfg.contact_tolerance)
        rest = scene.object_rest_pose
        start = np.array([rest[0], rest[1], float(planar_yaw(rest[3:]))])
        for k in range(per_object):
            b = k % ecfg.n_bins
            goal = sample_goal(start, b, ecfg, item_rng(seed, k))
            hand = scripted_placement(scene, configs, start, goal)
            planner = ScriptedPlanner(scene, hand, synth_cfg.fps, replan_every)
            result = Rollout(sim, ecfg).run(Task(obj, "A", b, goal, start), hand, planner)
            tried += 1
            if not result.success:
                continue
            f = result.frames
            action = f["action"].astype(np.float64)  # (T, 6 + J) targets, the last repeated
            n_wrist = f["observation.wrist"].shape[1]
            commanded = np.concatenate(
                [
                    np.concatenate(
                        [f["observation.wrist"][:1], f["observation.finger_joints"][:1]], 1
                    ),
                    action[:-1],
                ]
            )
            rec = dict(f)
            rec["observation.wrist"] = commanded[:, :n_wrist]
            rec["observation.finger_joints"] = commanded[:, n_wrist:]
            for key in SEQ_FEATURES:
                frames[key].append(np.asarray(rec[key]))
            lengths.append(len(action))
    if not lengths:
        return Demos({k: np.zeros((0,)) for k in SEQ_FEATURES}, np.zeros(0, np.int64), tried)
    out = {k: np.concatenate(v).astype(np.float32) for k, v in frames.items()}
    out["observation.contact"] = out["observation.contact"].astype(np.uint8)
    return Demos(out, np.asarray(lengths, np.int64), tried)


def merge_demos(seq, demos: Demos, history: int, future: int):
    """``seq`` (:class:`~stages.train.data.SequenceArrays`) with the demonstrations' frames
    and windows appended (their episode index is -1)."""
    if len(demos.lengths) == 0:
        return seq
    n0 = len(next(iter(seq.frames.values())))
    frames = {
        k: np.concatenate([v, demos.frames[k].astype(v.dtype)]) for k, v in seq.frames.items()
    }
    w, _ = window_indices(demos.lengths, history, future)
    return SequenceArrays(
        frames,
        np.concatenate([seq.windows, w + n0]),
        np.concatenate([seq.episode, np.full(len(w), -1, np.int64)]),
    )
