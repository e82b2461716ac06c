"""The scripted expert's pinch placements: the contact-building policy's training targets on
the objects the expert pinches (:func:`expert_placements`), the placements DexMove-Policy's
demonstrations (:mod:`stages.train.demos`) start from."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np

from stages.relocation.carry import grasp_placement
from stages.relocation.contact import planar_yaw
from stages.relocation.geometry import goal_offset
from stages.relocation.harness import TaskSpec, sample_goal
from stages.sim.scene_config import scene_from_config
from stages.train.clouds import CloudSource
from stages.train.reader import grasp_configs
from stages.train.streams import stream_rng

__all__ = ["ExpertPlacements", "expert_placements"]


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
    grasp_choice: str = "each",
    clouds: CloudSource | None = None,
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
        grasp_choice: ``each``: goal k's placement from the configuration it was drawn for;
            ``best``: from the expert's choice among all of the object's configurations
            (what :func:`~stages.relocation.scripted.scripted_controller` and so the
            demonstrations start from), for as many goals.
        clouds: each placement's cloud (:class:`~stages.train.clouds.CloudSource`: a fresh
            observed one per placement); None: the object's hull cloud.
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
        if clouds is None:
            clouds = CloudSource(objects, n_points, contacts_cfg.table.height)
        k = 0
        for c in mine:
            for _ in range(per_config):
                goal = sample_goal(start, k % spec.n_bins, spec, stream_rng(seed, "expert.goal", k))
                k += 1
                hand = grasp_placement(scene, [c] if grasp_choice == "each" else mine, start, goal)
                if hand is None:
                    continue
                pts.append(clouds(obj, rest))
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
