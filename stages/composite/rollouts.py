"""One work item's rollouts: the upstream inputs, the pairs' worlds, every row's records.

Per evaluation seed of the item, :func:`stages.composite.reuse.task_a_phase` runs the Task-A
phase of its rollouts once; every (pair, row) then runs from those held states
(:func:`stages.composite.reuse.run_rows`, the compose runtime's stages). A row's switches are
the runtime's (:data:`stages.compose.synthesis.METHODS`, by the paper's row name); a selector
item replaces the row's finger mask with the selector's. The residuals come from their stages'
artifacts through their readers: the Task-A stabilizer of the pair's Task A from the stabilize
artifact, the masked Task-B residual or the FullRes. residual of the pair from the compose
artifact; every row runs with the environment settings the residuals were trained with (the
stabilizer's bound ``stabilize.env.beta``; ``compose.env``: the Task-B bounds and the
transition length, equal to the stabilizer's), so all rows share one transition; a residual
acts on the dimensions of the mask it was trained with (its meta), where the row's mask gives
them to its side (the runtime's ``stabilizer_mask``/``residual_mask``).

A record is the runtime's (``stages.compose.runtime.RECORD_FIELDS``) with ``pair`` as
``"<TaskA>/<TaskB>"``, ``method`` the row id (:mod:`stages.composite.methods`, the paper's
name in ``row``), and ``selector``, ``mask``, ``mask_retention``, ``seed_index`` (evaluation
seed), ``rollout`` (index in that seed), ``seed`` (its 32-bit base) and, for selector rows,
``copied`` (the main row's record: same mask, same seeds) added; its ``success``
is checked against :func:`stages.composite.report.composite_success`.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from pathlib import Path
from typing import Any, NamedTuple

import torch

from stages.compose.reader import (
    PairWorld,
    ResidualBounds,
    get_method,
    load_fullres,
    load_pair,
    load_task_b_residual,
)
from stages.composite.items import CompositeInputError, Item
from stages.composite.methods import label
from stages.composite.recording import OwnershipRecorder
from stages.composite.report import composite_success
from stages.composite.reuse import run_rows, task_a_phase
from stages.composite.seeds import evaluation_seed
from stages.decompose.reader import object_dirs
from stages.primitives.reader import standalone_success
from stages.release.reader import load_mask_table
from stages.sim.hand_spec import load_hand_spec
from stages.stabilize.reader import load_stabilizer

__all__ = ["MCAP_DIR", "RolloutInputs", "run_item", "standalone_rates", "upstream_inputs"]

MCAP_DIR = "mcap"
HELD_STAGES = {"ik": "held_states", "policy": "held_policy"}


class RolloutInputs(NamedTuple):
    """What the rollouts read from the upstream artifacts (hashable: paths as strings)."""

    scene_cfg: Any
    hand: str
    objects: tuple[tuple[str, str], ...]
    held_dirs: tuple[str, ...]
    held_source: str
    release_gathered: str
    primitives_dirs: tuple[str, ...]
    compose_dirs: tuple[str, ...]
    stabilize_dirs: tuple[str, ...] = ()

    def mask_table(self):
        return load_mask_table(Path(self.release_gathered))

    def finger_names(self) -> tuple[str, ...]:
        return tuple(load_hand_spec(self.hand).finger_names)


def upstream_inputs(upstream: Mapping) -> RolloutInputs:
    """The inputs from the verified upstream views (the release config picks the held-state
    library the compose residuals were trained from)."""
    release = upstream["release"]
    source = release.config.held_source
    if release.gathered is None:
        raise CompositeInputError("the release artifact has no gathered/ (masks); run its gather")
    objs = object_dirs(upstream["decompose"].shard_dirs)
    return RolloutInputs(
        upstream["contacts"].config.scene,
        upstream["contacts"].config.hand,
        tuple(sorted((k, str(v)) for k, v in objs.items())),
        tuple(str(d) for d in upstream[HELD_STAGES[source]].shard_dirs),
        source,
        str(release.gathered),
        tuple(str(d) for d in upstream["primitives"].shard_dirs),
        tuple(str(d) for d in upstream["compose"].shard_dirs),
        tuple(str(d) for d in upstream["stabilize"].shard_dirs),
    )


def standalone_rates(upstream: Mapping) -> dict[str, float]:
    """Skill -> its frozen policy's standalone success rate (the primitives evaluation)."""
    counts = standalone_success(upstream["primitives"].shard_dirs)
    return {s: round(k / n, 6) for s, (k, n) in counts.items() if n}


@functools.lru_cache(maxsize=32)
def _world(inputs: RolloutInputs, task_a: str, task_b: str) -> PairWorld:
    return load_pair(
        task_a,
        task_b,
        scene_cfg=inputs.scene_cfg,
        object_dirs={k: Path(v) for k, v in inputs.objects},
        held_dirs=[Path(d) for d in inputs.held_dirs],
        held_source=inputs.held_source,
        release_gathered=Path(inputs.release_gathered),
        primitives_dirs=[Path(d) for d in inputs.primitives_dirs],
    )


@functools.lru_cache(maxsize=64)
def _residual(
    inputs: RolloutInputs, kind: str, task_a: str, task_b: str | None, nofinger: bool = False
):
    """``kind``: stabilizer, masked (the Task-B residual) or full; ``nofinger``: the −Finger
    row's (mask 11111) stabilizer and wrist-only Task-B residual."""
    if kind == "stabilizer":
        return load_stabilizer([Path(d) for d in inputs.stabilize_dirs], task_a, nofinger)
    dirs = [Path(d) for d in inputs.compose_dirs]
    if kind == "masked":
        return load_task_b_residual(dirs, task_a, task_b, nofinger=nofinger)
    return load_fullres(dirs, task_a, task_b)


def _trained_mask(policy) -> str | None:
    """The finger mask a residual was trained with (its meta; None: the row's)."""
    if policy is None:
        return None
    return (getattr(policy, "meta", None) or {}).get("finger_mask") or None


def _groups(item: Item, per_seed: int) -> dict[int, list[int]]:
    out: dict[int, list[int]] = {}
    for r in range(item.start, item.stop):
        out.setdefault(r // per_seed, []).append(r % per_seed)
    return out


def _record(raw: Mapping[str, Any], selector: str, method: str, s: int, retention) -> dict:
    r = dict(raw)
    a, b = r["pair"].split("__")
    ok = composite_success(r)
    if bool(r.pop("success")) != ok:
        raise RuntimeError(f"runtime success of {r} is not S_A*S_B")
    r.update(
        pair=f"{a}/{b}",
        method=method,
        row=label(method),
        selector=selector,
        mask=r.pop("finger_mask"),
        mask_retention=retention,
        seed_index=s,
        success=ok,
    )
    return r


def run_item(item: Item, cfg, upstream: Mapping, out_dir: Path) -> tuple[list[dict], list[str]]:
    """Every (pair, row) record of an item in (seed, pair, row, rollout) order, and the MCAP
    samples written (paths relative to ``out_dir``).

    Args:
        item: the work item.
        cfg: the composite config.
        upstream: the verified upstream views.
        out_dir: the shard's directory (MCAP samples go under ``mcap/``).
    """
    torch.set_num_threads(1)
    inputs = upstream_inputs(upstream)
    pcfg = upstream["primitives"].config
    env = upstream["compose"].config.env  # the residuals' bounds and transition, as trained
    beta = upstream["stabilize"].config.env.beta  # the stabilizer's, as trained
    bounds = ResidualBounds(
        beta,
        env.beta_wrist_translation,
        env.beta_wrist_rotation,
        env.beta_fingers,
        env.beta_fingers_full,
    )
    records, written = [], []
    sel_methods = tuple(cfg.selectors.methods)

    def run(world, starts, b, m, mask, base, s, ks, sample):
        pair = f"{item.task_a}/{b}"
        method = get_method(label(m))
        if mask:
            method = method._replace(finger_mask=mask)
        nof = m == "no_finger"  # its own residuals, trained with mask 11111
        stab = (
            _residual(inputs, "stabilizer", item.task_a, None, nof) if method.stabilizer else None
        )
        res = (
            _residual(inputs, method.b_residual, item.task_a, b, nof) if method.b_residual else None
        )
        recorders = {}
        if sample and starts[ks.index(0)].init_ok:
            recorders[0] = _recorder(world, method, pair, m, base, out_dir, pcfg.env.control_dt)
        try:
            raw = run_rows(
                world, method, starts, base, pcfg, stabilizer=stab, b_residual=res,
                num_envs=len(starts), transition_steps=env.transition_steps, bounds=bounds,
                stabilizer_mask=_trained_mask(stab), residual_mask=_trained_mask(res),
                task_b_view=env.task_b_view, recorders=recorders,
            )  # fmt: skip
        except BaseException:
            for rec in recorders.values():
                rec.__exit__(RuntimeError, None, None)
            raise
        for rec in recorders.values():
            r0 = raw[ks.index(0)]
            rec.update_metadata({k: str(r0[k]) for k in ("success", "failure_mode", "steps")})
            rec.__exit__(None, None, None)
            written.append(f"{MCAP_DIR}/{Path(rec.writer.path).name}")
        return raw

    for s, ks in _groups(item, cfg.rollouts_per_seed).items():
        base = evaluation_seed(cfg.seed, item.task_a, s)
        starts = task_a_phase(_world(inputs, item.task_a, item.task_b[0]), ks, base, pcfg, len(ks))
        main: dict[tuple[str, str], list[dict]] = {}
        for b in item.task_b if item.methods else ():
            world = _world(inputs, item.task_a, b)
            for m in item.methods:
                sample = s == 0 and 0 in ks and m in cfg.mcap_methods
                sample = sample and f"{item.task_a}/{b}" in cfg.mcap_pairs
                raw = run(world, starts, b, m, "", base, s, ks, sample)
                main[(b, m)] = raw
                records.extend(_record(x, "release", m, s, None) for x in raw)
        for b, selector, mask, retention in item.extras:
            world = _world(inputs, item.task_a, b)
            for m in sel_methods:
                copied = mask == world.mask.mask and (b, m) in main  # the main row itself
                raw = main[(b, m)] if copied else run(world, starts, b, m, mask, base, s, ks, False)
                rows = [_record(x, selector, m, s, retention) for x in raw]
                records.extend({**r, "copied": copied} for r in rows)
    return records, written


def _recorder(world: PairWorld, method, pair: str, m: str, base: int, out_dir: Path, dt: float):
    hand = world.scene.scene.hand
    mask = method.finger_mask or world.mask.mask
    name = f"{pair.replace('/', '__')}_{m}_0.mcap"
    meta = {"stage": "composite", "pair": pair, "row": label(m), "mask": mask, "seed": str(base)}
    meta["note"] = "from Task A's held state on (the Task-A phase runs in the skill scene)"
    return OwnershipRecorder(
        Path(out_dir) / MCAP_DIR / name,
        world.scene.model,
        {f.name: f.joints for f in hand.fingers},
        mask,
        hand.action_layout(),
        meta,
        dt=dt,
    ).__enter__()
