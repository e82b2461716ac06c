"""How much DexMove-Policy's output depends on each input, on real planner inputs (issue 30).

The ablation rows (``no_shear``, ``no_cross_finger``, ``heuristic_force``, ``no_desired_force``)
change only what the planner is fed. Whether that can matter at all is a property of the
trained planner, measured here without rollouts' outcome noise:

1. **Inputs.** The evaluation grid's tasks (``evaluate.*``, the validation split by default)
   are rolled out with ``--method`` (default ``oracle_placement``: the expert's placement, so
   the histories are in contact) exactly as the evaluate stage builds them; every planning
   call's inputs are recorded: DexMove-Policy's condition (hand, object pose, contact flags,
   force history, goal, TaFo-Net's desired forces) and TaFo-Net's (tactile history, object
   pose, goal). ``--mass-scale 3`` records them on the heavy objects.
2. **Sensitivity** (:func:`sensitivity`). DexMove-Policy samples its action chunk for every
   recorded input once as recorded and once with one input changed, with the same sampler
   noise (the same generator seed; at ``evaluate.temperature`` 0, the default, the sampler is
   deterministic anyway). The change of the chunk (each output dimension in units of its
   spread over the samples) is divided by the chunk's own spread across samples (a recorded
   sample against another one): 0 means the input is ignored, 1 that changing it moves the
   chunk as far as moving to another situation does. Rows: desired forces zeroed / of another
   sample / the ``heuristic_force`` rule / TaFo-Net ``no_shear``'s and ``no_cross``'s
   forecasts; the measured force history zeroed; contact flags and forces zeroed; the object
   pose history perturbed; and two controls: the goal of another sample (an input that must
   matter) and, at temperature > 0, another noise seed.
3. **TaFo-Net** (:func:`forecast_gaps`): how far ``tafonet_no_shear``'s and
   ``tafonet_no_cross``'s desired forces lie from ``tafonet``'s on the same inputs, against
   the spread of ``tafonet``'s across samples, and how much of the desired forces the last
   measured force already explains (R^2 of the persistence forecast); and the training
   pushes' forces: their scale, and how much of the desired forces of training (the recorded
   future forces) the last measured force explains.

::

    python -m benchmarks.planner_inputs --data /tmp/abl/data [--mass-scale 3] \\
        [--models /tmp/abl/nf/data/train] [--temperature 1] [--json out.json]

``--dexmove NAME`` / ``--tafonet NAME|zero`` replace the planner's models (a design
experiment's planner on the stage's own tasks and placements; ``zero``: desired forces 0),
``--rollouts-csv`` writes the rollouts' outcomes, and ``--paired SHARD|CSV ...`` compares
evaluate shards' (and such files') rollouts with ``--reference``'s on the same tasks
(discordant tasks, exact McNemar test).

``--models`` adds another train artifact's models (e.g. ``dexmove_no_force`` trained alone):
its DexMove-Policy variants get a row "the other model on the same inputs". The parameters
are read as ``python -m pipeline.stage evaluate`` reads them; the train artifacts are only
verified intact (as ``benchmarks.placement`` does).
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.placement import _shards
from benchmarks.planner_measures import (
    DEXMOVE_KEYS,
    derangement,
    force_persistence,
    forecast_gaps,
    forecasts,
    paired_outcomes,
    perturbations,
    sensitivity,
)
from pipeline import artifacts
from pipeline.config import apply_overrides, load_params
from pipeline.registry import (
    UpstreamView,
    all_stages,
    get_stage,
    load_stage_package,
    upstream_closure,
)
from pipeline.upstream import load_configs, load_upstream, stage_params_hash
from stages.datasets import EpisodeDataset
from stages.decompose.reader import object_dirs
from stages.evaluate import episode as episodes
from stages.evaluate.methods import METHODS, spec
from stages.evaluate.placement_quality import grid_tasks
from stages.evaluate.report import wilson_interval
from stages.evaluate.tasks import Item, evaluated_objects, task_spec
from stages.relocation.harness import Rollout
from stages.train.reader import held_out, model_dirs

ROOT = Path(__file__).resolve().parents[1]


class _Recorder:
    """Stands in for a planner's DexMove-Policy or TaFo-Net: forwards every call and records
    its inputs (TaFo-Net's are kept until the DexMove call of the same plan)."""

    def __init__(self, model: Any, log: list[dict[str, np.ndarray]], pending: dict):
        self.model, self.log, self.pending = model, log, pending
        self.config = model.config

    def predict(self, tactile, object_pose, goal):
        self.pending.update(tactile=tactile, tafo_pose=object_pose, tafo_goal=goal)
        return self.model.predict(tactile, object_pose, goal)

    def sample(self, batch, **kw):
        row = {k: np.asarray(batch[k][0], np.float32).copy() for k in DEXMOVE_KEYS}
        row.update({k: np.asarray(v[0], np.float32).copy() for k, v in self.pending.items()})
        self.pending.clear()
        action = self.model.sample(batch, **kw)
        row.update(
            out_joints=action.joints[0].numpy().copy(), out_wrist=action.wrist[0].numpy().copy()
        )
        self.log.append(row)
        return action


def record_inputs(
    items: Sequence[Item],
    cfg: Any,
    up: Mapping,
    method: str,
    mass_scale: float = 1.0,
    dexmove: str | None = None,
    tafonet: str | None = None,
) -> tuple[dict[str, np.ndarray], list[dict[str, Any]]]:
    """Every planning call's inputs along ``method``'s rollouts of ``items`` (as the evaluate
    stage runs them, at ``mass_scale``), stacked over calls, with the chunk the planner's
    DexMove-Policy returned (``out_joints``, ``out_wrist``); and one outcome per rollout.

    ``dexmove`` / ``tafonet`` (model names of the train artifacts) replace the planner's
    DexMove-Policy / TaFo-Net (``tafonet="zero"``: desired forces 0): a design experiment's
    planner on the same tasks and placements."""
    log: list[dict[str, np.ndarray]] = []
    outcomes = []
    for it in items:
        it = it._replace(method=method, mass_scale=mass_scale)
        ep = episodes.episode(it, cfg, up)
        hand, planner = episodes.hand_and_planner(method, ep, cfg, up)
        if dexmove is not None:
            planner.dexmove = ep.models[dexmove]
        if tafonet == "zero":
            planner.tafonet, planner.force_rule = None, 0.0
        elif tafonet is not None:
            planner.tafonet = ep.models[tafonet]
        pending: dict = {}
        planner.dexmove = _Recorder(planner.dexmove, log, pending)
        if planner.tafonet is not None:
            planner.tafonet = _Recorder(planner.tafonet, log, pending)
        n = len(log)
        result = Rollout(ep.sim, task_spec(cfg, ep.task.start, ep.task.goal)).run(
            ep.task, hand, planner
        )
        task = {k: getattr(it, k) for k in ("task", "object_id", "friction", "bin", "episode")}
        won = bool(result.success)
        outcomes.append({**task, "mass_scale": mass_scale, "success": won, "calls": len(log) - n})
    if not log:
        raise ValueError("no planning call was recorded (no rollout planned with DexMove)")
    keys = [k for k in log[0] if all(k in r for r in log)]
    return {k: np.stack([r[k] for r in log]) for k in keys}, outcomes


def _training_forces(up: Mapping, horizon: int) -> dict:
    """The synthesized training pushes' forces (held-out objects left out): their RMS and
    the persistence R^2 per horizon frame (:func:`force_persistence`)."""
    ds = EpisodeDataset(list(up["synthesize"].shard_dirs))
    meta = ds.episodes()
    keep = ~np.isin(meta["object_id"].astype(str), list(held_out(up)))
    lengths = meta["length"].astype(int)
    starts = np.cumsum(lengths) - lengths
    rows = np.concatenate(
        [np.arange(s, s + n) for s, n in zip(starts[keep], lengths[keep], strict=True)]
    )
    force = np.asarray(ds.frames("observation.force"))[rows]
    return {
        "rms": float(np.sqrt(np.mean(force**2))),
        "persistence_r2": force_persistence(force, lengths[keep], horizon),
        "episodes": int(keep.sum()),
    }


def _upstream(args: argparse.Namespace) -> tuple[Any, dict]:
    load_stage_package()
    sections = load_params(args.params, args.profile)
    sections = apply_overrides(sections, args.overrides, list(all_stages()))
    configs = load_configs(sections, upstream_closure("evaluate"))
    cfg = configs["evaluate"]
    data = args.data.resolve()
    up = {
        dep: load_upstream(dep, configs[dep], data, stage_params_hash(dep, configs))
        for dep in get_stage("evaluate").reads(cfg)
        if dep != "train"
    }
    shards = _shards(data / "train") + [s for m in args.models for s in _shards(m.resolve())]
    manifests = tuple(artifacts.verify_shard(d) for d in shards)
    up["train"] = UpstreamView("train", tuple(shards), manifests, configs["train"])
    return cfg, up


def paired(dirs: Sequence[Path], reference: str) -> int:
    """Print :func:`paired_outcomes` of the evaluate shards ``dirs`` (their ``rollouts.csv``
    and ``conditions.csv``), the grid and each condition apart."""
    rows = []
    for d in dirs:
        files = [d] if d.is_file() else [d / "rollouts.csv", d / "conditions.csv"]
        for path in files:
            if path.is_file():
                with open(path, newline="") as f:
                    rows += list(csv.DictReader(f))
    if not rows:
        print(f"error: no rollouts.csv in {[str(d) for d in dirs]}", file=sys.stderr)
        return 2
    groups: dict[tuple, list] = {}
    for r in rows:
        cond = (float(r.get("mass_scale") or 1.0), float(r.get("tactile_noise") or 0.0))
        groups.setdefault(cond, []).append(r)
    print(
        f"| condition | method | successes / rollouts [95 % Wilson] | only {reference} | "
        "only the method | McNemar p |"
    )
    print("|---|---|---|---|---|---|")
    for (mass, noise), part in sorted(groups.items()):
        for method, p in paired_outcomes(part, reference).items():
            lo, hi = wilson_interval(p["successes"], p["rollouts"]) or (0.0, 0.0)
            print(
                f"| mass x{mass}, noise {noise} | {method} | {p['successes']} / {p['rollouts']} "
                f"[{100 * lo:.0f}-{100 * hi:.0f} %] | {p['only_reference']} | "
                f"{p['only_method']} | {p['mcnemar_p']:.2f} |"
            )
    return 0


def _print_tables(table: Mapping, gaps: Mapping) -> None:
    print(
        "| DexMove-Policy input changed | chunk change / spread | joints | wrist pos | "
        "wrist rot | joints RMS [rad] | wrist RMS [mm] | end wrist [mm] |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for name, r in table.items():
        print(
            f"| {name} | {r['ratio']:.3f} | {r['joints_ratio']:.3f} | {r['wrist_pos_ratio']:.3f} "
            f"| {r['wrist_rot_ratio']:.3f} | {r['joints_rms']:.4f} | {r['wrist_pos_rms']:.2f} "
            f"| {r['end_wrist_mm']:.2f} |"
        )
    if gaps:
        print("\n| TaFo-Net | gap to tafonet / spread | gap RMS | forecast RMS | persistence R^2 |")
        print("|---|---|---|---|---|")
        for name, g in gaps.items():
            print(
                f"| {name} | {g['gap_ratio']:.3f} | {g['gap_rms']:.2e} | {g['rms']:.2e} "
                f"| {g['persistence_r2']:.3f} |"
            )


def _write_outcomes(path: Path, label: str, outcomes: Sequence[Mapping]) -> None:
    """The rollouts' outcomes as ``rollouts.csv`` rows (for ``--paired``), method ``label``."""
    keys = ("method", "object_id", "friction", "bin", "episode", "mass_scale", "success")
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, keys)
        w.writeheader()
        for o in outcomes:
            w.writerow({"method": label, **{k: o[k] for k in keys[1:]}})


def _check_args(args: argparse.Namespace) -> str | None:
    """What is wrong with the recording arguments, in one line (None: nothing)."""
    if args.method not in METHODS:
        return f"--method {args.method!r} is no method; valid: {list(METHODS)}"
    s = spec(args.method)
    if s.dexmove is None or s.open_loop or s.scripted_closure:
        valid = [m for m in METHODS if spec(m).dexmove and not spec(m).open_loop]
        valid = [m for m in valid if not spec(m).scripted_closure]
        return f"--method {args.method!r} does not re-plan with DexMove-Policy; valid: {valid}"
    if args.tasks < 0 or args.mass_scale <= 0:
        return f"--tasks must be >= 0 and --mass-scale > 0, got {args.tasks}, {args.mass_scale}"
    return None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=ROOT / "data", help="artifact root")
    ap.add_argument("--params", type=Path, default=ROOT / "params.yaml")
    ap.add_argument("--profile", default="default")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="K=V")
    ap.add_argument("--method", default="oracle_placement", help="the rollouts recorded")
    ap.add_argument("--dexmove", help="replace the planner's DexMove-Policy (a model name)")
    ap.add_argument("--tafonet", help="replace the planner's TaFo-Net (a model name, or zero)")
    ap.add_argument("--tasks", type=int, default=0, help="first N grid tasks only (0: all)")
    ap.add_argument("--mass-scale", type=float, default=1.0, help="3: the heavy condition")
    ap.add_argument("--temperature", type=float, help="sampler noise (default evaluate's)")
    ap.add_argument("--seed", type=int, default=0, help="the sampler noise and permutations")
    ap.add_argument(
        "--pose-noise", type=float, nargs=2, default=(0.005, 0.05), metavar=("M", "RAD")
    )
    ap.add_argument("--models", type=Path, action="append", default=[], help="extra train root")
    ap.add_argument("--json", type=Path, help="also write the tables here")
    ap.add_argument("--rollouts-csv", type=Path, help="also write the outcomes here")
    ap.add_argument(
        "--paired",
        type=Path,
        nargs="+",
        metavar="SHARD",
        help="instead: compare evaluate shards' (or --rollouts-csv files') rollouts with "
        "--reference's on the same tasks",
    )
    ap.add_argument("--reference", default="oracle_placement", help="for --paired")
    args = ap.parse_args(argv)
    if args.paired:
        try:
            return paired(args.paired, args.reference)
        except KeyError as exc:
            print(f"error: {exc.args[0]}", file=sys.stderr)
            return 2
    problem = _check_args(args)
    if problem:
        print(f"error: {problem}", file=sys.stderr)
        return 2
    cfg, up = _upstream(args)
    loaded = episodes._models(
        tuple((k, str(v)) for k, v in sorted(model_dirs(up["train"].shard_dirs).items()))
    )
    dex_name = args.dexmove or "dexmove"
    need = [m for m in (dex_name, "tafonet", args.tafonet) if m and m != "zero"]
    if any(m not in loaded for m in need):
        print(
            f"error: the train artifacts hold {sorted(loaded)}, not all of {need}", file=sys.stderr
        )
        return 2
    temperature = cfg.temperature if args.temperature is None else args.temperature
    dirs = up["decompose"].shard_dirs
    objects = evaluated_objects(cfg, up["decompose"].config.split, dirs, object_dirs(dirs))
    items = grid_tasks(cfg, objects)[: args.tasks or None]
    t0 = time.process_time()
    inputs, outcomes = record_inputs(
        items, cfg, up, args.method, args.mass_scale, args.dexmove, args.tafonet
    )
    t_roll = time.process_time() - t0
    n = len(inputs["goal"])
    rng = np.random.default_rng(args.seed)
    perm = derangement(n, rng)
    tafos = {k: v for k, v in loaded.items() if k.startswith("tafonet")}
    pred = forecasts(tafos, inputs) if "tactile" in inputs else {}
    mean_force = float(episodes.episode(items[0], cfg, up).mean_force)
    rows = perturbations(
        inputs,
        perm,
        rng,
        cfg.heuristic_force or mean_force,
        tuple(args.pose_noise),
        {k: v for k, v in pred.items() if k != "tafonet"},
    )
    dex = loaded[dex_name]
    others = {k: v for k, v in loaded.items() if k.startswith("dexmove") and k != dex_name}
    table = sensitivity(dex, inputs, rows, perm, temperature, args.seed, others)
    gaps = forecast_gaps(pred, inputs["forces"], perm) if pred else {}
    # the recorded desired forces are the planner's TaFo-Net's (one call at a time)
    fed = args.tafonet or "tafonet"
    recorded = float(np.abs(pred[fed] - inputs["desired_forces"]).max()) if fed in pred else None
    train_forces = _training_forces(up, dex.config.future)
    cpu = time.process_time() - t0
    wins = sum(o["success"] for o in outcomes)
    label = f"{args.method}[dexmove={dex_name},tafonet={fed}]"
    print(
        f"{label} on {list(objects)} x{args.mass_scale:g} mass: {len(outcomes)} rollouts "
        f"({wins} succeeded), {n} planning calls, temperature {temperature:g}; "
        f"{t_roll:.1f} + {cpu - t_roll:.1f} CPU-s; batched TaFo-Net vs recorded: {recorded}"
    )
    _print_tables(table, gaps)
    measured = float(np.sqrt(np.mean(inputs["forces"][:, -1] ** 2)))
    r2 = ", ".join(f"{r:.2f}" for r in train_forces["persistence_r2"])
    print(
        f"\nforces RMS: training pushes {train_forces['rms']:.2e} "
        f"({train_forces['episodes']} episodes), these rollouts measured {measured:.2e}, "
        f"desired {float(np.sqrt(np.mean(inputs['desired_forces'] ** 2))):.2e}; training "
        f"desired forces (future forces) explained by the last measured one, R^2 per frame "
        f"ahead: {r2}"
    )
    if args.rollouts_csv:
        _write_outcomes(args.rollouts_csv, label, outcomes)
    if args.json:
        out = dict(method=label, objects=list(objects), mass_scale=args.mass_scale)
        out.update(temperature=temperature, rollouts=outcomes, samples=n, sensitivity=table)
        out.update(tafonet=gaps, training_forces=train_forces, measured_force_rms=measured)
        out["cpu_s"] = round(cpu, 2)
        args.json.write_text(json.dumps(out, indent=2, sort_keys=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
