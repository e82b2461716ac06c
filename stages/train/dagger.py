"""DAgger for DexMove-Policy: the scripted expert takes over from the states the policy reaches.

The scripted demonstrations (:mod:`stages.train.demos`) start from the expert's own placements
and stay on the expert's path; a policy trained on them drifts off it from the varied
placements the contact-building policy makes, and then meets states it never saw (a can
squeezed too high, the wrist lagging behind the object, the pinch half closed). Here the
trained policy itself relocates every training object from randomized pinch placements, and at
a random re-plan the scripted expert (:class:`~stages.relocation.carry.CarryPlanner`, resumed
from the commanded hand state the policy left: :meth:`~stages.relocation.carry.CarryPlanner.
take_over`) finishes the rollout. The successful rollouts are kept with the policy's part as
history only (:attr:`~stages.train.demos.Demos.first`): their windows teach the expert's way
back from the policy's own mistakes, and the policy is fine-tuned on them together with its
original data (one DAgger round, Ross et al. 2011, with the expert's takeover in place of
relabelling every state: the expert is a stateful tracker, so its actions are only defined
along its own rollout).

The policy's desired forces come from the heuristic rule (a constant force on every finger in
contact, the ``heuristic_force`` method of the evaluation): TaFo-Net trains in another shard.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from stages.decompose.reader import object_dirs
from stages.policies import DexMovePolicy, TrainConfig, Trainer
from stages.policies.common import config_to_dict
from stages.relocation.carry import CarryPlanner, grasp_placement
from stages.relocation.contact import ContactConfig, planar_yaw
from stages.relocation.geometry import goal_offset
from stages.relocation.harness import (
    Chunk,
    Planner,
    Rollout,
    RolloutResult,
    Simulation,
    Task,
    TaskSpec,
    sample_goal,
)
from stages.relocation.planners import make_planner
from stages.relocation.scripted import PINCH_SQUEEZE
from stages.sim.scene_config import scene_from_config
from stages.synthesize.reader import SynthesizeConfig
from stages.train import data, demos
from stages.train.config import TrainStageConfig
from stages.train.data import SEQ_FEATURES
from stages.train.demos import (
    Demos,
    commanded_frames,
    fitted_placement,
    pack_demos,
)
from stages.train.reader import grasp_configs, held_out
from stages.train.streams import stream_rng, stream_seed

__all__ = [
    "DAGGER_PARAMS",
    "DaggerSettings",
    "TakeoverPlanner",
    "dagger_round",
    "dagger_rollouts",
]

DAGGER_PARAMS = ("dagger_per_object", "dagger_takeover", "dagger_steps")
"""DexMove-Policy params of the DAgger round only (not part of the first training's key)."""


class TakeoverPlanner:
    """``policy`` for its first ``calls`` re-plans, then ``expert`` from the state it reached.

    Args:
        policy: the learned planner.
        expert: the scripted carry of the same placement (resumed at the takeover).
        calls: re-plans left to the policy (>= 1).
    """

    def __init__(self, policy: Planner, expert: CarryPlanner, calls: int):
        if calls < 1:
            raise ValueError(f"the policy needs >= 1 re-plan before the takeover, got {calls}")
        self.policy, self.expert, self.calls = policy, expert, calls
        self.takeover_frame: int | None = None  # frame the expert's first target executes at
        self._last: tuple[int, Chunk] | None = None

    def __call__(self, history: list[dict[str, np.ndarray]], goal: np.ndarray) -> Chunk:
        t = len(history) - 1
        if self.takeover_frame is None and self.calls > 0:
            self.calls -= 1
            chunk = self.policy(history, goal)
            self._last = (t, chunk)
            return chunk
        if self.takeover_frame is None:
            start, chunk = self._last  # type: ignore[misc]
            i = min(t - 1 - start, len(chunk.joints) - 1)  # the target executed at frame t - 1
            self.expert.take_over(chunk.wrist[i], chunk.joints[i], t)
            self.takeover_frame = t
        return self.expert(history, goal)


@dataclass(frozen=True)
class DaggerSettings:
    """How many expert-finished policy rollouts of each object, and how they run.

    Attributes:
        per_object: rollouts per object.
        seed: base seed; rollout k of an object draws from (seed, k).
        force_rule: the desired force on every finger in contact [the force unit of the data].
        max_calls: most re-plans before the takeover (>= 1).
        max_time: rollout time limit [s].
        replan_every: frames per chunk.
    """

    per_object: int
    seed: int
    force_rule: float
    max_calls: int
    max_time: float = 2.0
    replan_every: int = 2


def dagger_rollouts(
    policy: DexMovePolicy,
    objects: Mapping[str, Path],
    contacts_cfg,
    contacts_dirs: Sequence[Path],
    synth_cfg: SynthesizeConfig,
    heldout: Sequence[str],
    settings: DaggerSettings,
) -> Demos:
    """Policy rollouts finished by the scripted expert on every pinchable training object.

    Rollout k of an object: a goal from every yaw bin in turn (:func:`sample_goal`, friction A);
    the expert's pinch of a random grasp configuration for it, turned, shifted and refitted as
    the contact-building policy's placements are (:func:`~stages.train.demos.fitted_placement`;
    the unfitted pinch where the fit fails); the policy for U{1, ``max_calls``} re-plans, then
    the expert. Only successes are kept, with ``first`` at the takeover frame.

    Args:
        policy: the trained DexMove-Policy.
        objects: object id -> decompose object directory (with object.xml).
        contacts_cfg: the contacts stage config (scene, table friction A).
        contacts_dirs: contacts shard directories (the grasp-mode configurations).
        synth_cfg: the synthesize config (frame rate, contact tolerance).
        heldout: object ids never used.
        settings: rollouts per object, seed, force rule and takeover (:class:`DaggerSettings`).
    """
    if settings.max_calls < 1:
        raise ValueError(f"train.dexmove.dagger_takeover must be >= 1, got {settings.max_calls}")
    grasps = grasp_configs(contacts_dirs)
    frames: dict[str, list[np.ndarray]] = {k: [] for k in SEQ_FEATURES}
    lengths, first, tried = [], [], 0
    for obj in sorted(objects):
        mine = [c for c in grasps if c.object_id == obj]
        if obj in heldout or not mine or settings.per_object == 0:
            continue
        xml = objects[obj] / "object.xml"
        scene = scene_from_config(contacts_cfg, xml)
        sim = Simulation(scene, synth_cfg.fps, synth_cfg.contact_tolerance)
        for result, planner in _object_rollouts(policy, sim, xml, obj, mine, settings):
            tried += 1
            if not result.success or planner.takeover_frame is None:
                continue
            rec = commanded_frames(result.frames)
            for key in SEQ_FEATURES:
                frames[key].append(np.asarray(rec[key]))
            lengths.append(len(result.frames["action"]))
            first.append(planner.takeover_frame)
    return pack_demos(frames, lengths, tried, first)


def _object_rollouts(
    policy: DexMovePolicy,
    sim: Simulation,
    xml: Path,
    obj: str,
    grasps: Sequence[ContactConfig],
    settings: DaggerSettings,
) -> Iterator[tuple[RolloutResult, TakeoverPlanner]]:
    """The rollouts of one object with its grasp-mode configurations ``grasps``, in order
    (a rollout whose goal no configuration can pinch is skipped), with their planners."""
    s, scene, fps = settings, sim.scene, sim.fps
    spec = TaskSpec(max_time=s.max_time, replan_every=s.replan_every)
    rest = scene.object_rest_pose
    start = np.array([rest[0], rest[1], float(planar_yaw(rest[3:]))])
    for k in range(s.per_object):
        b = k % spec.n_bins
        goal = sample_goal(start, b, spec, stream_rng(s.seed, "dagger.goal", k))
        rng = stream_rng(s.seed, "dagger.place", k)
        config = grasps[int(rng.integers(len(grasps)))]
        hand = grasp_placement(scene, [config], start, goal)
        if hand is None:
            continue
        offset = goal_offset(start, goal)[0]
        fitted = fitted_placement(sim, xml, hand, offset, rng)
        hand = hand if fitted is None else fitted
        learned = make_planner(
            "heuristic_force",
            {"dexmove": policy},
            None,  # type: ignore[arg-type]  (no library: not the open-loop baseline)
            offset,
            hand[6:],
            s.force_rule,
            torch.Generator().manual_seed(stream_seed(s.seed, "dagger.sample", k)),
            True,
            0.0,
        )
        expert = CarryPlanner(scene, hand, fps, s.replan_every, PINCH_SQUEEZE)
        planner = TakeoverPlanner(learned, expert, int(rng.integers(1, s.max_calls + 1)))
        yield Rollout(sim, spec).run(Task(obj, "A", b, goal, start), hand, planner), planner


def dagger_round(
    model: DexMovePolicy,
    arrays: dict[str, np.ndarray],
    cfg: TrainStageConfig,
    upstream: Mapping[str, Any],
    tc: TrainConfig,
    root: Path | None,
    hand_pos: np.ndarray,
) -> tuple[dict[str, np.ndarray], Any, dict[str, Any]]:
    """One DAgger round of the trained DexMove-Policy: its expert-finished rollouts on the
    training objects (:func:`dagger_rollouts`), then ``dagger_steps`` of fine-tuning on them
    and ``arrays`` together (turned copies as the first training's, about ``hand_pos``, the
    scene's wrist origin). Returns (the aggregate arrays, the fine-tuning result, its
    metrics). With a resume ``root`` the rollouts are stored beside it and the fine-tuning
    checkpoints under ``<root>.dagger-<hash of the DAgger params>``."""
    s = cfg.dexmove
    held = held_out(upstream)
    contact = arrays["contacts"] > 0
    force = float(arrays["forces"][contact].mean()) if contact.any() else 0.0
    key = json.dumps([getattr(s, k) for k in DAGGER_PARAMS])
    tag = f"{root.name if root else ''}.dagger-{hashlib.sha256(key.encode()).hexdigest()[:8]}"
    path = None if root is None else root.with_name(f"{tag}.npz")
    if path is not None and path.exists():
        rolled = demos.load_demos(path)
    else:
        rolled = dagger_rollouts(
            model,
            object_dirs(upstream["decompose"].shard_dirs),
            upstream["contacts"].config,
            upstream["contacts"].shard_dirs,
            upstream["synthesize"].config,
            held,
            DaggerSettings(
                s.dagger_per_object, cfg.seed, force, s.dagger_takeover, s.demo_max_time
            ),
        )
        if path is not None:
            demos.save_demos(path, rolled)
    empty = data.SequenceArrays(
        {k: np.zeros((0, *v.shape[1:]), v.dtype) for k, v in rolled.frames.items()},
        np.zeros((0, cfg.history + cfg.future), np.int64),
        np.zeros(0, np.int64),
    )
    seq = demos.merge_demos(empty, rolled, cfg.history, cfg.future)
    added = data.dexmove_arrays(seq, cfg.history) if len(seq.windows) else {}
    if added and s.rotations > 1:
        added = data.with_rotations(added, s.rotations, hand_pos)
    if added:
        arrays = {k: np.concatenate([v, added[k].astype(v.dtype)]) for k, v in arrays.items()}
    fine = TrainConfig(**{**config_to_dict(tc), "steps": s.dagger_steps, "seed": cfg.seed + 1})
    droot = None if root is None else root.with_name(tag)
    trainer = Trainer(model, arrays, fine, droot)
    trainer.resume()
    result = trainer.run()
    info = {
        "dagger_rollouts": int(rolled.tried),
        "dagger_kept": int(len(rolled.lengths)),
        "dagger_windows": int(len(seq.windows)),
        "dagger_force_rule": round(force, 6),
    }
    return arrays, result, info
