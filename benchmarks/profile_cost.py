"""Benchmark: CPU-seconds per work item of every stage, projected to each profile's item counts.

Runs every stage of the graph through the framework (:func:`pipeline.runner.run_stage`) on tiny
inputs in a temporary directory, in this process with one worker, timing each work item in CPU
seconds (``time.process_time``). The tiny runs keep a profile's per-item settings (model sizes,
push distance, rollout length, mesh settings) and shrink only its counts (objects, samples,
attempts, trials, steps, episodes), so a unit's cost is measured at that profile's settings;
profiles whose per-item settings equal the default's reuse its measurement. The projection
multiplies each stage's CPU-s per unit (a contacts sample per mode, a synthesize push
configuration, a held_states attempt, a release trial, a training step per model, an evaluate
rollout, a decomposed object) by the unit count the profile's params give.

Train is measured at two step counts (``--steps``, after a warm-up run): the difference is the
CPU per training step of each model at that profile's size; the scripted demonstrations (made
by the first model that needs them) are projected per demonstration.

Contacts is measured at the profile's ``chunk_size`` with one full chunk per object and mode
(the batched IK and the lazy grasp fits share a chunk: a smaller one costs more per sample).
A profile whose objects are YCB scans (``full``) has its decompose and contacts rows measured
on real scans when ``--ycb-root`` names some (e.g. ``../shared/ycb``: every scan there,
decomposed with that profile's settings); without it they come from the procedural objects
and the table says so.

In the same run it measures the raw ``mj_step`` rate of the contacts scene (the hand over the
table with ``can_small``): the ``mj_step`` column is a unit's cost in raw steps of that scene,
comparable across machines and loads.

    python -m benchmarks.profile_cost [--profiles default study full] [--ycb-objects 88]
        [--ycb-root ../shared/ycb] [--stages decompose contacts]   (a prefix of the graph)
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")

import mujoco  # noqa: E402

from benchmarks.profile_units import STAGES, unit_counts  # noqa: E402
from pipeline.config import load_params  # noqa: E402
from pipeline.executors import SerialExecutor  # noqa: E402
from pipeline.registry import load_stage_package  # noqa: E402
from pipeline.runner import RunSpec, run_stage  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
OBJECTS = ["can_small", "can_large", "ball"]  # can_large, ball: the held-out objects (split)
DEMOS_UNITS = 4 + 2  # primitives: a skill's demonstrations + its expert's evaluation episodes
EVAL_UNITS = 2  # primitives: a skill's policy evaluation episodes

# counts only: every other key keeps the profile's value
TINY = {
    "decompose": {
        "source": "procedural",
        "ycb_root": "",
        "objects": OBJECTS,
        "scales": [],
        "split": {"validation": ["can_large"], "test": ["ball"]},
    },
    # contacts: one chunk of the profile's chunk_size per object and mode (contacts_counts)
    "contacts": {"num_shards": 1},
    # one training object (synthesize skips held-out ones): 12 configurations, so that the
    # full profile's 50 cm pushes accept a few
    "synthesize": {"configs_per_object": 12, "num_shards": 1, "mcap_episodes": 0},
    "held_states": {"skills": ["GraspBall"], "max_attempts": 8, "chunk_size": 8},
    # a Task-A and a Task-B skill; the policy's steps are set per run (two runs, as train's)
    "primitives": {
        "skills": ["GraspBall", "PushButton"],
        "num_shards": 2,  # one per skill (a shard's demonstrations share one width)
        "demos": 4,
        "eval_episodes": 2,
        "mcap_samples": 0,
    },
    # rollouts of the tiny (barely trained) policy: most run to the time limit, an upper
    # bound of a real policy's attempt, which stops once the hold has lasted
    "held_policy": {"skills": ["GraspBall"], "attempts": 4, "chunk_size": 4},
    # the IK library: the tiny policy holds too few states; a trial costs the same on either
    "release": {
        "skills": ["GraspBall"],
        "trials_per_mask": 1,
        "chunk_size": 32,
        "held_source": "ik",
    },
    "train": {
        "num_shards": 1,
        "threads": 1,
        "dexmove": {"demos_per_object": 2},
        "contact": {"expert_placements": 2},
    },
    "evaluate": {"episodes_per_cell": 1, "num_shards": 1},
}
COUNT_KEYS = {
    "decompose": {"source", "ycb_root", "objects", "scales", "split"},
    "contacts": {"push_samples", "grasp_samples", "hold_samples", "num_shards"},
    "synthesize": {"configs_per_object", "num_shards", "mcap_episodes"},
    "held_states": {"skills", "max_attempts", "chunk_size", "mcap_samples"},
    "primitives": {"skills", "num_shards", "demos", "eval_episodes", "mcap_samples", "steps"},
    "held_policy": {"skills", "attempts", "chunk_size", "num_shards"},
    "release": {"skills", "trials_per_mask", "chunk_size", "mcap_samples", "held_source"},
    "train": {
        "num_shards",
        "threads",
        "checkpoint_every",
        "log_every",
        "steps",
        "demos_per_object",
        "expert_placements",
    },
    "evaluate": {"episodes_per_cell", "num_shards"},
}


class CpuTimer(SerialExecutor):
    """Runs items in this process and keeps each item's CPU seconds and result."""

    def __init__(self) -> None:
        self.log: list[tuple[Any, Any, float]] = []

    def map(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> Iterator[Any]:
        for item in items:
            t0 = time.process_time()
            out = fn(item)
            self.log.append((item, out[0], time.process_time() - t0))
            yield out


def merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        out[k] = merge(out.get(k) or {}, v) if isinstance(v, dict) else v
    return out


def per_item_settings(sections: dict) -> dict:
    """A profile's sections without their count keys (what a unit's cost depends on)."""

    def strip(d: Any, drop: set) -> Any:
        if not isinstance(d, dict):
            return d
        return {k: strip(v, drop) for k, v in d.items() if k not in drop}

    return {s: strip(sections.get(s, {}), COUNT_KEYS[s]) for s in STAGES}


def raw_step_rate(xml: Path, sections: dict) -> float:
    """Raw mj_step per CPU-second of the contacts scene (hand, table, object), at rest."""
    from pipeline.runner import load_configs
    from stages.sim.scene_config import scene_from_config

    cfg = load_configs(sections, ["contacts"])["contacts"]
    model = scene_from_config(cfg, str(xml)).model
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    n, t0 = 0, time.process_time()
    while time.process_time() - t0 < 1.0:
        for _ in range(200):
            mujoco.mj_step(model, data)
        n += 200
    return n / (time.process_time() - t0)


CHUNK_CAP = 256  # most contacts samples per object and mode a measurement runs


def contacts_counts(sections: dict) -> dict:
    """The contacts section's sample counts for a measurement: one chunk of the profile's
    ``chunk_size`` (at most :data:`CHUNK_CAP`) per object and mode."""
    from pipeline.runner import load_configs

    n = min(load_configs(sections, ["contacts"])["contacts"].chunk_size, CHUNK_CAP)
    return {"contacts": {f"{m}_samples": n for m in ("push", "grasp", "hold")}}


def measure_scans(profile: str, params: Path, ycb_root: Path) -> dict[str, float]:
    """CPU-s per unit of decompose and contacts (and contacts' acceptance) on the YCB scans
    under ``ycb_root``, at ``profile``'s per-item settings."""
    sections = merge(load_params(params, profile), TINY)
    scans = {"source": "ycb", "ycb_root": str(ycb_root.resolve()), "objects": []}
    sections = merge(sections, {"decompose": {**scans, "split": {"validation": [], "test": []}}})
    sections = merge(sections, contacts_counts(sections))
    data = Path(tempfile.mkdtemp(prefix=f"dexforge-cost-{profile}-ycb-"))
    unit: dict[str, tuple[float, float]] = {}
    try:
        for stage in ("decompose", "contacts"):
            for _, res, cpu in run(stage, sections, data):
                rec = res.record or {}
                rows = [(stage, cpu, 1)]
                if stage == "contacts":
                    rows = [
                        (f"contacts:{rec['mode']}", cpu, rec["samples"]),
                        (f"accept:{rec['mode']}", rec["accepted"], rec["samples"]),
                    ]
                for row, c, u in rows:
                    c0, u0 = unit.get(row, (0.0, 0.0))
                    unit[row] = (c0 + c, u0 + u)
    finally:
        shutil.rmtree(data, ignore_errors=True)
    return {k: c / max(u, 1e-9) for k, (c, u) in unit.items()}


def run(stage: str, sections: dict, data: Path) -> list[tuple[Any, Any, float]]:
    timer = CpuTimer()
    run_stage(RunSpec(stage, sections, data, REPO, force=True), timer)
    return timer.log


def measure(
    profile: str, params: Path, steps: tuple[int, int], stages: Sequence[str] = STAGES
) -> dict[str, Any]:
    """CPU-s per unit of ``stages`` (a prefix of :data:`STAGES`) at ``profile``'s per-item
    settings (tiny counts)."""
    sections = merge(load_params(params, profile), TINY)
    sections = merge(sections, contacts_counts(sections))
    data = Path(tempfile.mkdtemp(prefix=f"dexforge-cost-{profile}-"))
    unit: dict[str, tuple[float, float]] = {}  # row -> (cpu seconds, units)

    def add(row: str, cpu: float, units: float) -> None:
        c, u = unit.get(row, (0.0, 0.0))
        unit[row] = (c + cpu, u + units)

    try:
        for stage in [s for s in STAGES[:7] if s in stages]:
            if stage == "primitives":  # two policy lengths: the difference is per step
                by_steps = {}
                for n in (steps[0], *steps):
                    s = merge(sections, {"primitives": {"policy": {"steps": n}}})
                    by_steps[n] = [res.payload["cpu_s"] for _, res, _ in run(stage, s, data)]
                a, b = steps
                for ca, cb in zip(by_steps[a], by_steps[b], strict=True):
                    add("primitives:train", cb["train"] - ca["train"], b - a)
                    add("primitives:demos", cb["demos_and_expert_eval"], DEMOS_UNITS)
                    add("primitives:eval", cb["policy_eval"], EVAL_UNITS)
                sections = s  # the artifact held_policy and release read: the last run's
                continue
            for _, res, cpu in run(stage, sections, data):
                rec = res.record or {}
                if stage == "contacts":
                    add(f"contacts:{rec['mode']}", cpu, rec["samples"])
                    add(f"accept:{rec['mode']}", rec["accepted"], rec["samples"])
                else:
                    field = {
                        "synthesize": "configs",
                        "held_states": "attempts",
                        "held_policy": "attempts",
                        "release": "trials",
                    }.get(stage)
                    add(stage, cpu, rec[field] if field else 1)
        train = {}
        # the first run warms up (imports, torch kernels)
        for n in (steps[0], *steps) if "train" in stages else ():
            shutil.rmtree(data / ".cache", ignore_errors=True)  # demos computed in both runs
            s = merge(
                sections, {"train": {m: {"steps": n} for m in ("tafonet", "dexmove", "contact")}}
            )
            train[n] = {res.key: cpu for _, res, cpu in run("train", s, data)}
        a, b = steps
        demo_users = [m for m in train.get(a, ()) if m.startswith("tafonet") or m == "dexmove"]
        for m in train.get(a, ()):
            add(f"train:{m}", train[b][m] - train[a][m], b - a)
        if len(demo_users) > 1:  # the first demo user computed them, the next one loaded them
            n_demos = 2 * (len(OBJECTS) - 2)  # demos_per_object 2 on the one training object
            add("train:demos", train[a][demo_users[0]] - train[a][demo_users[1]], n_demos)
        for _, _, cpu in run("evaluate", s, data) if "evaluate" in stages else ():
            add("evaluate", cpu, 1)  # on the models of the last train run
        xml = next((data / "decompose").glob("shard-*/objects/can_small/object.xml"))
        rate = raw_step_rate(xml, sections)
    finally:
        shutil.rmtree(data, ignore_errors=True)
    return {"per_unit": {k: c / max(u, 1e-9) for k, (c, u) in unit.items()}, "rate": rate}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--profiles", nargs="+", default=["default", "study", "full"])
    p.add_argument("--params", type=Path, default=REPO / "params.yaml")
    p.add_argument("--steps", type=int, nargs=2, default=[2, 8], help="train steps of the 2 runs")
    p.add_argument("--ycb-objects", type=int, default=88, help="objects of a YCB source")
    p.add_argument(
        "--ycb-root",
        type=Path,
        default=None,
        help="YCB scans for a YCB profile's decompose and contacts rows (e.g. ../shared/ycb)",
    )
    p.add_argument(
        "--stages", nargs="+", default=list(STAGES), help="a prefix of the graph to measure"
    )
    args = p.parse_args()
    if list(args.stages) != list(STAGES[: len(args.stages)]):
        p.error(f"--stages must be a prefix of {' '.join(STAGES)}, got {' '.join(args.stages)}")
    load_stage_package()
    measured: dict[str, dict] = {}
    rows: dict[str, dict[str, tuple[float, float]]] = defaultdict(dict)
    rates = {}
    on_scans: list[str] = []
    for prof in args.profiles:
        sections = load_params(args.params, prof)
        key = repr(per_item_settings(sections))
        t0 = time.perf_counter()
        if key not in measured:
            measured[key] = measure(prof, args.params, tuple(args.steps), args.stages)
            print(f"measured {prof}: {time.perf_counter() - t0:.0f} s wall", flush=True)
        m = measured[key]
        if args.ycb_root and sections.get("decompose", {}).get("source") == "ycb":
            t0 = time.perf_counter()
            scans = measure_scans(prof, args.params, args.ycb_root)
            m = {**m, "per_unit": {**m["per_unit"], **scans}}
            on_scans.append(prof)
            print(f"measured {prof} on scans: {time.perf_counter() - t0:.0f} s wall", flush=True)
        rates[prof] = m["rate"]
        counts = unit_counts(sections, m["per_unit"].get("accept:push", 0.0), args.ycb_objects)
        for row, n in counts.items():
            if row.split(":")[0] not in args.stages:
                continue
            rows[row][prof] = (n, m["per_unit"].get(row, float("nan")))
    load = os.getloadavg()
    print(
        f"\nmachine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"load average {load[0]:.1f}; CPU seconds (process_time), 1 worker"
    )
    for p in args.profiles:
        if load_params(args.params, p).get("decompose", {}).get("source") != "ycb":
            continue
        where = f"the scans under {args.ycb_root}" if p in on_scans else "procedural objects"
        print(f"{p}: decompose and contacts rows measured on {where}")
    print(
        "raw mj_step of the contacts scene: "
        + ", ".join(f"{p} {r:,.0f}/CPU-s" for p, r in rates.items())
    )
    profs = args.profiles
    head = "| stage (unit) | " + " | ".join(f"{p} units | {p} CPU-s/unit" for p in profs)
    head += " | mj_step/unit (default) | " + " | ".join(f"{p} CPU-h" for p in profs) + " |"
    print(head)
    print("|" + "---|" * (2 + 3 * len(profs)))
    totals = dict.fromkeys(profs, 0.0)
    for row, per in rows.items():
        cells = []
        for p in profs:  # a row a profile lacks (a model only study/full train): 0 units
            n, c = per.get(p, (0.0, 0.0))
            cells.append(f"{n:,.0f} | {c:.4g}")
        steps_eq = per.get(profs[0], (0.0, 0.0))[1] * rates[profs[0]]
        hours = []
        for p in profs:
            n, c = per.get(p, (0.0, 0.0))
            totals[p] += n * c / 3600
            hours.append(f"{n * c / 3600:.3g}")
        print(
            f"| {row} | " + " | ".join(cells) + f" | {steps_eq:,.0f} | " + " | ".join(hours) + " |"
        )
    print(
        "| **total** | "
        + " | ".join(" | " for _ in profs)
        + " | | "
        + " | ".join(f"**{totals[p]:.3g}**" for p in profs)
        + " |"
    )


if __name__ == "__main__":
    main()
