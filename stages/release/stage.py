"""The release stage: release tests of every finger mask on every Task-A skill, mask selection.

Work items are chunks of ``chunk_size`` trials over (skill, mask, trial): skills in config
order, then the 2^F masks of an F-fingered hand in :func:`stages.release.masks.all_masks`
order, then trial index.
Trial ``t`` of a skill tests mask ``t // N`` (``N = trials_per_mask``) and restores a held state
drawn by its own seed (``item_seed(seed, global trial index)``). Shard layout::

    trials.parquet                    one row per trial (incl. free_range, see trials)
    mcap/<skill>_<mask>_<t>.mcap      the shard's first ``mcap_samples`` trials, replayed

The stage-level outputs need every trial, so :meth:`Release.gather` writes them after all
shards exist, under ``data/release/gathered/`` (with its own manifest)::

    mask_table.parquet                per (skill, mask): retention, clean release, open
                                      fraction, residual dexterity (free range share)
    prompts/<TaskA>__<TaskB>.md       what an external chooser reads
    masks/<TaskA>__<TaskB>/mask.json  chosen finger mask and its joint-level action masks

One shard or many give the same gathered files.
"""

from __future__ import annotations

import functools
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import mujoco
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from pipeline.errors import InputError
from pipeline.registry import (
    ItemContext,
    ItemResult,
    ShardContext,
    ShardOutput,
    Stage,
    item_rng,
    register,
)
from stages.decompose.reader import object_dirs
from stages.held.recording import MCAP_DIR, EpisodeRecorder
from stages.held.scene import scene_tools
from stages.held.skills import SKILLS
from stages.held.states import FingerprintMismatch, mismatch_message
from stages.held_policy.reader import load_policy_held_states
from stages.held_states.reader import load_held_states
from stages.release.config import ReleaseConfig
from stages.release.masks import all_masks, expand_mask, mask_name
from stages.release.selectors import Selection, make_selector, pair_key, render_prompt
from stages.release.trials import HeldStart, MaskStats, TrialScene, mask_statistics, run_trial
from stages.sim.hand_spec import HandSpec, load_hand_spec

__all__ = [
    "MASK_TABLE",
    "TRIALS_FILE",
    "Release",
    "ReleaseInputError",
    "ReleaseItem",
    "finalize",
    "gather_rows",
    "tables_from_rows",
]

TRIALS_FILE = "trials.parquet"
MASK_TABLE = "mask_table.parquet"
REPO_ROOT = Path(__file__).resolve().parents[2]
"""The repository this code lies in (base of relative paths when no repo_root is given)."""


class ReleaseInputError(InputError):
    """A release shard is missing what the gather step needs."""


class ReleaseItem(NamedTuple):
    """A chunk of release trials of one skill (skill-local trial indices [start, stop))."""

    skill: str
    object_xml: str
    scene_cfg: Any
    held_dirs: tuple[str, ...]
    start: int
    stop: int
    global_base: int
    trials_per_mask: int
    held_source: str = "ik"


HELD_STAGES = {"ik": "held_states", "policy": "held_policy"}
"""``release.held_source`` -> the stage whose held-state library the trials start from."""


@functools.lru_cache(maxsize=8)
def _library(held_dirs: tuple[str, ...], skill: str, source: str = "ik"):
    load = load_policy_held_states if source == "policy" else load_held_states
    return load([Path(d) for d in held_dirs], skill)


@register
class Release(Stage):
    name = "release"
    summary = "release tests of all finger masks per Task-A skill; one chosen mask per task pair"
    config = ReleaseConfig
    # both libraries are inputs (the graph is static); release.held_source picks one
    inputs = ("decompose", "contacts", "held_states", "held_policy")
    outputs = "trials.parquet, mask_table.parquet, prompts/*.md, masks/<A>__<B>/mask.json"

    @classmethod
    def reads(cls, cfg: ReleaseConfig) -> tuple[str, ...]:
        """The library ``held_source`` picks, not the other (which need not exist)."""
        other = {"ik": "held_policy", "policy": "held_states"}[cfg.held_source]
        return tuple(n for n in cls.inputs if n != other)

    def plan(self, cfg: ReleaseConfig, upstream: Mapping, repo_root: Path) -> list[ReleaseItem]:
        objects = object_dirs(upstream["decompose"].shard_dirs)
        scene_cfg = upstream["contacts"].config.scene
        held = upstream[HELD_STAGES[cfg.held_source]]
        held_dirs = tuple(str(d) for d in held.shard_dirs)
        items, base = [], 0
        for skill in cfg.skills:
            lib = _library(held_dirs, skill, cfg.held_source)  # no states: a clear error
            xml = str(Path(objects[lib.object_id]) / "object.xml")
            scene, _, fingerprint = scene_tools(scene_cfg, xml)
            if fingerprint != lib.fingerprint:
                raise FingerprintMismatch(
                    mismatch_message(skill, lib.parts, scene.model, HELD_STAGES[cfg.held_source])
                )
            per_skill = 2 ** len(scene.hand.fingers) * cfg.trials_per_mask  # every finger mask
            for start in range(0, per_skill, cfg.chunk_size):
                stop = min(per_skill, start + cfg.chunk_size)
                items.append(
                    ReleaseItem(
                        skill,
                        xml,
                        scene_cfg,
                        held_dirs,
                        start,
                        stop,
                        base + start,
                        cfg.trials_per_mask,
                        cfg.held_source,
                    )
                )
            base += per_skill
        if cfg.selector.kind == "external":
            _check_choices(cfg, upstream["contacts"].config.hand, repo_root)
        return items

    def process(self, item: ReleaseItem, ctx: ItemContext) -> ItemResult:
        cfg: ReleaseConfig = ctx.cfg
        rows = [run_item_trial(cfg, item, t) for t in range(item.start, item.stop)]
        key = f"{item.skill}/{item.start}"
        record = {"trials": len(rows), "retained": sum(r["retained"] for r in rows)}
        return ItemResult(key, True, None, record, payload=(item, rows))

    def write_shard(self, results: Sequence[ItemResult], ctx: ShardContext) -> ShardOutput:
        rows = [row for r in results for row in r.payload[1]]
        pq.write_table(pa.Table.from_pylist(rows), ctx.out_dir / TRIALS_FILE)
        written = _write_samples(ctx.cfg, [r.payload for r in results], ctx.out_dir)
        summary: dict[str, Any] = {"counts": _counts(rows), "mcap": written}
        return ShardOutput({"trials": len(rows)}, summary)

    def gather(
        self,
        shard_dirs: Sequence[Path],
        cfg: ReleaseConfig,
        upstream: Mapping,
        out_dir: Path,
        repo_root: Path | None = None,
    ) -> Mapping[str, Any]:
        """Mask table, prompts and one mask.json per task pair from every shard's trials.

        ``repo_root``: base of a relative external ``choices_file`` (None: the repository this
        code lies in).
        """
        rows = gather_rows(shard_dirs)
        root = Path(repo_root) if repo_root is not None else REPO_ROOT
        chosen = finalize(cfg, rows, upstream["contacts"].config.hand, out_dir, root)
        return {"trials": len(rows), "chosen": chosen}

    def metrics(self, summaries: Sequence[Mapping[str, Any]]) -> Mapping[str, Any]:
        counts: dict[str, dict[str, list[float]]] = {}
        for s in summaries:
            for skill, masks in s.get("counts", {}).items():
                for mask, c in masks.items():
                    acc = counts.setdefault(skill, {}).setdefault(mask, [0, 0, 0])
                    for i in range(3):
                        acc[i] += c[i]
        out: dict[str, Any] = {}
        for skill, masks in counts.items():
            table = {
                m: {"retention": round(c[1] / c[0], 4), "clean": round(c[2] / c[0], 4)}
                for m, c in sorted(masks.items())
            }
            out[skill] = table
        return out


def _check_choices(cfg: ReleaseConfig, hand_name: str, repo_root: Path) -> None:
    """Validate an external choice file before any trial runs (pairs, masks, min_released)."""
    hand = load_hand_spec(hand_name)
    selector = make_selector(cfg.selector, hand.finger_names, repo_root)
    pairs = [pair_key(a, b) for a in cfg.skills for b in cfg.task_b]
    selector.validate(pairs, [mask_name(m) for m in all_masks(len(hand.fingers))])


def run_item_trial(cfg: ReleaseConfig, item: ReleaseItem, t: int, on_step=None) -> dict:
    """Run skill-local trial ``t`` of an item (seeded by its global index) and return its row.

    Args:
        cfg: the release config.
        item: the work item holding trial ``t``.
        t: skill-local trial index in [item.start, item.stop).
        on_step: per-step callback passed to :func:`stages.release.trials.run_trial`.
    """
    lib = _library(item.held_dirs, item.skill, item.held_source)
    scene, fmap, model_print = scene_tools(item.scene_cfg, item.object_xml)
    masks = all_masks(len(scene.hand.fingers))
    rng = item_rng(cfg.seed, item.global_base + t - item.start)
    mask = masks[t // item.trials_per_mask]
    k = int(rng.integers(lib.size))
    data = mujoco.MjData(scene.model)
    out = run_trial(
        TrialScene(scene, fmap, model_print),
        data,
        HeldStart(lib.state[k], lib.reference[k], lib.fingerprint),
        mask,
        cfg.trial,
        rng,
        on_step=on_step,
    )
    return {
        "skill": item.skill,
        "mask": mask_name(mask),
        "trial": t % item.trials_per_mask,
        "state_index": k,
        "config_id": int(lib.config_id[k]),
        "retained": out.retained,
        "clean": out.clean,
        "displacement": out.displacement,
        "open_fraction": out.open_fraction,
        "free_range": out.free_range,
        "finger_force": out.finger_force.tolist(),
    }


def _write_samples(cfg: ReleaseConfig, payloads: Sequence, out_dir: Path) -> list[str]:
    """Re-run the shard's first ``cfg.mcap_samples`` trials with an MCAP recorder.

    The re-run is the same trial (same seed, exact restore), so its outcome is the row's.
    """
    written: list[str] = []
    for item, rows in payloads:
        for t, row in zip(range(item.start, item.stop), rows, strict=True):
            if len(written) >= cfg.mcap_samples:
                return written
            scene, fmap, _ = scene_tools(item.scene_cfg, item.object_xml)
            name = f"{item.skill}_{row['mask']}_{t:06d}.mcap"
            meta = {
                "stage": "release",
                "skill": item.skill,
                "mask": row["mask"],
                "trial": str(t),
                "config_id": str(row["config_id"]),
            }
            path = Path(out_dir) / MCAP_DIR / name
            with EpisodeRecorder(path, scene, fmap, meta) as rec:
                again = run_item_trial(cfg, item, t, on_step=rec)
                rec.update_metadata(
                    {"retained": str(again["retained"]), "clean": str(again["clean"])}
                )
            if again["retained"] != row["retained"] or again["displacement"] != row["displacement"]:
                raise RuntimeError(f"release trial {item.skill}/{t} did not replay exactly")
            written.append(f"{MCAP_DIR}/{name}")
    return written


def _counts(rows: Sequence[dict]) -> dict[str, dict[str, list[int]]]:
    out: dict[str, dict[str, list[int]]] = {}
    for r in rows:
        c = out.setdefault(r["skill"], {}).setdefault(r["mask"], [0, 0, 0])
        c[0] += 1
        c[1] += int(r["retained"])
        c[2] += int(r["clean"])
    return out


def gather_rows(shard_dirs: Sequence[Path]) -> list[dict]:
    """Every trial row of a release artifact, in shard order (= global trial order).

    Raises:
        ReleaseInputError: a shard lacks its trials table.
    """
    rows: list[dict] = []
    for d in shard_dirs:
        path = Path(d) / TRIALS_FILE
        if not path.is_file():
            raise ReleaseInputError(f"release shard {str(d)!r} has no {TRIALS_FILE}")
        rows.extend(pq.read_table(path).to_pylist())
    return rows


def tables_from_rows(rows: Sequence[dict], joints_per_finger: Sequence[int]) -> list[MaskStats]:
    """Per (skill, mask) statistics from per-trial rows (see :func:`mask_statistics`)."""
    return mask_statistics(list(rows), tuple(joints_per_finger))


def finalize(
    cfg: ReleaseConfig, rows: Sequence[dict], hand_name: str, out_dir: Path, repo_root: Path
) -> dict[str, str]:
    """Write the per-mask table, the prompts and one mask.json per task pair.

    Args:
        cfg: the release config.
        rows: every trial row of the stage (e.g. all shards' trials.parquet).
        hand_name: the hand the masks are expanded over (``contacts.hand``).
        out_dir: where to write.
        repo_root: base of a relative external choice file.

    Returns:
        Pair name -> chosen mask digits.
    """
    hand = load_hand_spec(hand_name)
    fingers = hand.finger_names
    table = tables_from_rows(rows, [len(f.joints) for f in hand.fingers])
    out_dir = Path(out_dir)
    pq.write_table(pa.Table.from_pylist([s._asdict() for s in table]), out_dir / MASK_TABLE)
    selector = make_selector(cfg.selector, fingers, repo_root)
    chosen = {}
    for task_a in cfg.skills:
        mine = [s for s in table if s.skill == task_a]
        for task_b in cfg.task_b:
            name = f"{task_a}__{task_b}"
            prompt = render_prompt(
                task_a,
                SKILLS[task_a].description,
                task_b,
                mine,
                fingers,
                cfg.selector.task_b_needs,
            )
            (out_dir / "prompts").mkdir(exist_ok=True)
            (out_dir / "prompts" / f"{name}.md").write_text(prompt)
            pick = selector.select(task_a, task_b, mine)
            doc = _mask_doc(cfg, hand, task_a, task_b, pick, mine)
            path = out_dir / "masks" / name / "mask.json"
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(doc, indent=2, allow_nan=False))
            chosen[pair_key(task_a, task_b)] = pick.mask
    return chosen


def _mask_doc(
    cfg: ReleaseConfig,
    hand: HandSpec,
    task_a: str,
    task_b: str,
    pick: Selection,
    mine: Sequence[MaskStats],
) -> dict[str, Any]:
    """The mask.json of a task pair: the selector's ``pick`` among the (skill ``task_a``)
    statistics ``mine``, as fingers, action layout and action masks of ``hand``."""
    fingers = hand.finger_names
    finger_mask = np.array([c == "1" for c in pick.mask])
    am = expand_mask(hand, finger_mask)
    layout = hand.action_layout()
    stats = next(s for s in mine if s.mask == pick.mask)
    return {
        "task_a": task_a,
        "task_b": task_b,
        "selector": cfg.selector.kind,
        "mask": pick.mask,
        "score": pick.score,
        "why": pick.why,
        "fingers": list(fingers),
        "task_a_fingers": [f for f, m in zip(fingers, finger_mask, strict=True) if m],
        "task_b_fingers": [f for f, m in zip(fingers, finger_mask, strict=True) if not m],
        "action_layout": list(layout),
        "task_a_action_mask": am.task_a.astype(int).tolist(),
        "task_b_action_mask": am.task_b.astype(int).tolist(),
        "task_a_actions": [n for n, m in zip(layout, am.task_a, strict=True) if m],
        "task_b_actions": [n for n, m in zip(layout, am.task_b, strict=True) if m],
        "stats": {
            k: (None if isinstance(v, float) and not np.isfinite(v) else v)
            for k, v in stats._asdict().items()
            if k not in ("skill", "mask")
        },
    }
