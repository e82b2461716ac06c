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
kept, up to their success frame. :func:`expert_placements` gives the contact-building policy
the expert's pinch placements of the same objects.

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
from stages.contacts.table import read_contacts, to_numpy
from stages.relocation.carry import grasp_placement
from stages.relocation.contact import ContactConfig, planar_yaw
from stages.relocation.geometry import goal_offset
from stages.relocation.harness import Rollout, Simulation, Task, TaskSpec, sample_goal
from stages.relocation.scripted import scripted_controller
from stages.synthesize.config import SynthesizeConfig
from stages.synthesize.stage import push_configs
from stages.train.data import SEQ_FEATURES, SequenceArrays, object_points, window_indices

__all__ = [
    "Demos",
    "ExpertPlacements",
    "expert_placements",
    "grasp_configs",
    "merge_demos",
    "scripted_demos",
]


class Demos(NamedTuple):
    """Recorded demonstrations, flat frames in the synthesize feature names."""

    frames: dict[str, np.ndarray]  # feature -> (N_frames, ...)
    lengths: np.ndarray  # (E,) frames per demonstration
    tried: int  # rollouts run (kept ones are ``len(lengths)``)


def grasp_configs(contacts_dirs: Sequence[Path]) -> list[ContactConfig]:
    """Grasp-mode configurations of the contacts artifact with the thumb (the last pad) and at
    least one finger touching (a pinch), in config-id order."""
    table = read_contacts(list(contacts_dirs))
    cols = {k: table.column(k).to_pylist() for k in ("config_id", "object_id", "mode")}
    hand_q, pose = to_numpy(table, "hand_q"), to_numpy(table, "object_pose")
    contact = to_numpy(table, "in_contact").astype(bool)
    normal = to_numpy(table, "contact_normal_obj")
    out = []
    for i in np.argsort(np.asarray(cols["config_id"]), kind="stable"):
        if cols["mode"][i] != "grasp" or not (contact[i][-1] and contact[i][:-1].any()):
            continue
        out.append(
            ContactConfig(
                int(cols["config_id"][i]),
                cols["object_id"][i],
                hand_q[i],
                pose[i],
                contact[i],
                normal[i].reshape(-1, 3),
            )
        )
    return out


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
    grasps = grasp_configs(contacts_dirs)
    frames: dict[str, list[np.ndarray]] = {k: [] for k in SEQ_FEATURES}
    lengths, tried = [], 0
    for obj in sorted(objects):
        configs = [c for c in every if c.object_id == obj]
        grasp = [c for c in grasps if c.object_id == obj]
        if obj in heldout or not (configs or grasp) or per_object == 0:
            continue
        scene = scene_from_config(contacts_cfg, objects[obj] / "object.xml")
        sim = Simulation(scene, synth_cfg.fps, synth_cfg.contact_tolerance)
        rest = scene.object_rest_pose
        start = np.array([rest[0], rest[1], float(planar_yaw(rest[3:]))])
        for k in range(per_object):
            b = k % ecfg.n_bins
            goal = sample_goal(start, b, ecfg, item_rng(seed, k))
            hand, planner, _ = scripted_controller(
                scene, configs, grasp, start, goal, synth_cfg.fps, replan_every
            )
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


class ExpertPlacements(NamedTuple):
    """Contact-policy samples of the scripted expert's caging pinches."""

    points: np.ndarray  # (N, P, 3) object clouds, table frame [m]
    goal: np.ndarray  # (N, 3) goal offsets (:func:`~stages.relocation.geometry.goal_offset`)
    hand: np.ndarray  # (N, 6 + J) the expert's placements
    objects: tuple[str, ...]  # objects covered (their push configurations are not needed)


def expert_placements(
    objects: Mapping[str, Path],
    contacts_cfg,
    contacts_dirs: Sequence[Path],
    heldout: Sequence[str],
    per_config: int,
    n_points: int,
    seed: int,
) -> ExpertPlacements:
    """The placements :func:`~stages.relocation.carry.grasp_placement` makes for random goals
    (:func:`~stages.relocation.harness.sample_goal`, every yaw bin cycled) from each grasp
    configuration of each training object: what the contact-building policy must learn where
    the expert (and so every demonstration) pinches instead of pushing.

    Args:
        objects: object id -> decompose object directory (with object.xml).
        contacts_cfg: the contacts stage config (scene).
        contacts_dirs: contacts shard directories.
        heldout: object ids never used.
        per_config: goals per grasp configuration.
        n_points: points per object cloud.
        seed: base seed; goal k of an object comes from (seed, k).
    """
    spec = TaskSpec()
    pts, goals, hands, covered = [], [], [], []
    grasps = grasp_configs(contacts_dirs)
    for obj in sorted(objects):
        mine = [c for c in grasps if c.object_id == obj]
        if obj in heldout or not mine or per_config == 0:
            continue
        scene = scene_from_config(contacts_cfg, objects[obj] / "object.xml")
        rest = scene.object_rest_pose
        start = np.array([rest[0], rest[1], float(planar_yaw(rest[3:]))])
        cloud = object_points(
            objects[obj] / "object.xml", n_points, rest, contacts_cfg.table.height
        )
        k = 0
        for c in mine:
            for _ in range(per_config):
                goal = sample_goal(start, k % spec.n_bins, spec, item_rng(seed, k))
                k += 1
                hand = grasp_placement(scene, [c], start, goal)
                if hand is None:
                    continue
                pts.append(cloud)
                goals.append(goal_offset(start, goal)[0])
                hands.append(hand)
        covered.append(obj)
    if not pts:
        return ExpertPlacements(
            np.zeros((0, n_points, 3), np.float32),
            np.zeros((0, 3), np.float32),
            np.zeros((0, 0), np.float32),
            (),
        )
    return ExpertPlacements(
        np.stack(pts).astype(np.float32),
        np.stack(goals).astype(np.float32),
        np.stack(hands).astype(np.float32),
        tuple(covered),
    )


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
