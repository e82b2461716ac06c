"""The synthesize stage: stable pushes from push-mode contact configurations, labelled episodes.

Work items are chunks of push-mode contact configurations (in contacts' global order). Each
configuration gets its own generator from (seed, configuration index), so results do not depend
on chunking, shard count or worker count. Per configuration up to ``attempts`` push directions
are simulated (rejection sampling); the first stable one is labelled once per augmentation sigma.

Shard layout: a LeRobot-v3-like dataset (see :mod:`stages.datasets.lerobot`) plus
``mcap/episode-<index>.mcap`` for the first ``mcap_episodes`` episodes.
"""

from __future__ import annotations

import functools
import json
from collections import Counter, defaultdict
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.errors import UsageError
from pipeline.registry import (
    ItemContext,
    ItemResult,
    ShardContext,
    ShardOutput,
    Stage,
    item_rng,
    register,
)
from stages.datasets import EpisodeDataset, write_episodes
from stages.decompose.reader import object_dirs
from stages.ik.hand import hand_ik_problem
from stages.sim.mcap.episode import write_episode_mcap
from stages.sim.scene_config import scene_from_config
from stages.sim.tactile import TactilePads
from stages.synthesize.config import SynthesizeConfig
from stages.synthesize.episodes import (
    EPISODE_META_KEYS,
    FEATURES,
    episode_arrays,
    episode_task,
    write_sample_mcaps,
)
from stages.synthesize.labels import label_push
from stages.synthesize.push import ContactConfig, PushSimulator, push_direction
from stages.synthesize.reader import push_configs

__all__ = ["Synthesize", "Workbench"]


class Workbench:
    """Per-process simulation objects of one object's scene (built once, reused)."""

    def __init__(self, contacts_cfg: Any, object_xml: Path, cfg: SynthesizeConfig):
        self.scene = scene_from_config(contacts_cfg, object_xml)
        self.sim = PushSimulator(self.scene, cfg)
        self.pads = TactilePads(self.scene)
        self.ik = hand_ik_problem(self.scene, cfg)
        self.friction = float(self.scene.model.geom_friction[self.scene.table_geom_id, 0])


@functools.lru_cache(maxsize=16)
def _workbench(contacts_cfg: Any, object_xml: str, cfg: SynthesizeConfig) -> Workbench:
    return Workbench(contacts_cfg, Path(object_xml), cfg)


def synthesize_config(
    contact: ContactConfig, index: int, wb: Workbench, cfg: SynthesizeConfig
) -> dict[str, Any]:
    """Rejection-samples up to ``pushes_per_config`` stable pushes of one configuration and
    labels each."""
    rng = item_rng(cfg.seed, index)
    reasons: list[str] = []
    steps = 0
    episodes: list[dict[str, Any]] = []
    for _ in range(cfg.attempts):
        direction = push_direction(contact, cfg.direction_spread, rng)
        yaw = np.deg2rad(rng.uniform(-cfg.yaw_range, cfg.yaw_range)) if cfg.yaw_range else 0.0
        result = wb.sim.simulate(contact, direction, yaw)
        steps += result.steps
        reasons.append(result.reason)
        if result.accepted:
            labels = label_push(
                wb.sim,
                wb.pads,
                wb.ik,
                contact,
                result.frames,
                cfg.augment_sigmas,
                rng,
                cfg.ik_iterations,
            )
            p = len(episodes) // len(cfg.augment_sigmas)
            episodes += [
                episode_arrays(contact, result, lab, sigma, k, wb.friction, index, cfg, p)
                for k, (lab, sigma) in enumerate(zip(labels, cfg.augment_sigmas, strict=True))
            ]
            if p + 1 >= cfg.pushes_per_config:
                break
    return {
        "object_id": contact.object_id,
        "reasons": reasons,
        "steps": steps,
        "episodes": episodes,
    }


@register
class Synthesize(Stage):
    name = "synthesize"
    summary = "stable pushes in MuJoCo -> force-conditioned trajectories with tactile fields"
    config = SynthesizeConfig
    inputs = ("decompose", "contacts")
    outputs = "meta/info.json, meta/episodes/..., data/chunk-000/file-000.parquet, mcap/*.mcap"

    def plan(self, cfg: SynthesizeConfig, upstream: Mapping, repo_root: Path) -> list[tuple]:
        # the training set: validation and test objects (decompose.split) are never trained
        # on, so they are not synthesized (evaluate reads their contacts, not their pushes)
        held = set(upstream["decompose"].config.split.held_out)
        configs = [c for c in push_configs(upstream, cfg) if c.object_id not in held]
        chunks = []
        for start in range(0, len(configs), cfg.chunk_size):
            chunks.append((start, tuple(configs[start : start + cfg.chunk_size])))
        return chunks

    def process(self, item: tuple, ctx: ItemContext) -> ItemResult:
        start, configs = item
        cfg = ctx.cfg
        objects = object_dirs(ctx.upstream["decompose"].shard_dirs)
        contacts_cfg = ctx.upstream["contacts"].config
        results = []
        for j, contact in enumerate(configs):
            wb = _workbench(contacts_cfg, str(objects[contact.object_id] / "object.xml"), cfg)
            results.append(synthesize_config(contact, start + j, wb, cfg))
        n_eps = sum(len(r["episodes"]) for r in results)
        record = {
            "configs": len(configs),
            "episodes": n_eps,
            "steps": sum(r["steps"] for r in results),
        }
        return ItemResult(f"configs-{start}", True, None, record, payload=results)

    def write_shard(self, results: Sequence[ItemResult], ctx: ShardContext) -> ShardOutput:
        per_config = [r for item in results for r in item.payload]
        episodes = [e for r in per_config for e in r["episodes"]]
        frames = {
            name: np.concatenate([e["frames"][name] for e in episodes])
            if episodes
            else np.zeros((0, *FEATURES[name].shape), FEATURES[name].dtype)
            for name in FEATURES
        }
        meta = {k: [e["meta"][k] for e in episodes] for k in EPISODE_META_KEYS}
        write_episodes(
            ctx.out_dir,
            FEATURES,
            frames,
            [e["length"] for e in episodes],
            meta,
            fps=ctx.cfg.fps,
            tasks=[episode_task(e["meta"]) for e in episodes],
            robot_type="dexforge_hand",
            extra_info={"stage": "synthesize"},
        )
        write_sample_mcaps(ctx, episodes[: ctx.cfg.mcap_episodes])
        per_object: dict[str, dict[str, Any]] = defaultdict(
            lambda: {"configs": 0, "accepted": 0, "pushes": 0, "rejected": Counter()}
        )
        for r in per_config:
            o = per_object[r["object_id"]]
            o["configs"] += 1
            o["accepted"] += bool(r["episodes"])
            o["pushes"] += len(r["reasons"])
            o["rejected"].update(x for x in r["reasons"] if x != "accepted")
        summary = {
            "per_object": {
                k: {**v, "rejected": dict(v["rejected"])} for k, v in sorted(per_object.items())
            },
            "steps": int(sum(r["steps"] for r in per_config)),
        }
        rejected = Counter()
        for v in per_object.values():
            rejected.update(v["rejected"])
        counts = {
            "items": len(results),
            "configs": len(per_config),
            "accepted_configs": sum(bool(r["episodes"]) for r in per_config),
            "pushes": sum(len(r["reasons"]) for r in per_config),
            "episodes": len(episodes),
            "frames": int(sum(e["length"] for e in episodes)),
            **{f"rejected_pushes_{k}": v for k, v in sorted(rejected.items())},
        }
        return ShardOutput(counts, summary)

    def export_episode(
        self,
        shard_dirs: Sequence[Path],
        cfg: SynthesizeConfig,
        upstream: Mapping,
        episode: int,
        output: Path,
    ) -> Path:
        dataset = EpisodeDataset(shard_dirs)
        if not 0 <= episode < dataset.num_episodes:
            raise UsageError(
                f"episode {episode} is out of range; the artifact has "
                f"{dataset.num_episodes} episodes (0..{dataset.num_episodes - 1})"
            )
        meta = {k: v[episode] for k, v in dataset.episodes().items()}
        objects = object_dirs(upstream["decompose"].shard_dirs)
        scene = scene_from_config(
            upstream["contacts"].config, objects[str(meta["object_id"])] / "object.xml"
        )
        info = {k: str(v) for k, v in meta.items()}
        info["artifact_id"] = ",".join(
            json.loads((d / "manifest.json").read_text())["artifact_id"] for d in shard_dirs
        )
        return write_episode_mcap(output, scene, dataset.episode(episode), dataset.fps, info)

    def metrics(self, summaries: Sequence[Mapping[str, Any]]) -> Mapping[str, Any]:
        totals: dict[str, Counter] = defaultdict(Counter)
        for s in summaries:
            for obj, v in s.get("per_object", {}).items():
                totals[obj].update(
                    {"configs": v["configs"], "accepted": v["accepted"], "pushes": v["pushes"]}
                )
        per_object = {
            obj: {
                "accept_rate": round(v["accepted"] / max(1, v["configs"]), 3),
                "configs": v["configs"],
            }
            for obj, v in sorted(totals.items())
        }
        configs = sum(v["configs"] for v in totals.values())
        accepted = sum(v["accepted"] for v in totals.values())
        return {"accept_rate": round(accepted / max(1, configs), 3), "per_object": per_object}
