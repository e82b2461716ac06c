"""Synthesize throughput against the physical limit: the raw ``mj_step`` rate of the same scenes.

Builds small decompose + contacts artifacts in a temporary directory, then, in one run:

1. raw: for every push-mode configuration, the same settle + push controls stepped with a bare
   ``mj_step`` loop from the same initial state (the physical limit of this scene and load);
2. stage (1 worker): ``synthesize_config`` on the same configurations: rollout, checks, labels,
   IK and tactile fields; its simulated steps per second of wall time;
3. the whole stage through the framework with 1 and 2 workers (process pool).

Prints a table, the ratio stage/raw per worker, the 2-worker speed-up, accepted trajectories per
second and the projected time of the full profile's 2M trajectories here and on 1,000 cores.

    python -m benchmarks.synthesize [--objects can_small box ...] [--configs 8]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

import stages.synthesize.stage as synth  # noqa: E402
from pipeline.executors import LocalExecutor, SerialExecutor  # noqa: E402
from pipeline.runner import RunSpec, load_configs, load_upstream, run_stage, stage_params_hash  # noqa: E402
from stages.decompose.reader import object_dirs  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
FULL_TRAJECTORIES = 2_000_000


def raw_rate(wb: synth.Workbench, contact, direction) -> tuple[int, float]:
    """Steps and seconds of a bare mj_step loop over one push's controls."""
    sim = wb.sim
    ctrl0 = sim._start(contact)
    ctrl = sim.controls(ctrl0, direction)
    m, d = sim.model, sim.data
    t0 = time.perf_counter()
    for k in range(len(ctrl)):
        d.ctrl[:] = ctrl[k]
        mujoco.mj_step(m, d)
    return len(ctrl), time.perf_counter() - t0


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--objects", nargs="+", default=["can_small", "can_large", "box", "mug"])
    p.add_argument("--configs", type=int, default=64, help="push configurations per object")
    p.add_argument("--samples", type=int, default=256, help="contacts push samples per object")
    args = p.parse_args()
    data = Path(tempfile.mkdtemp(prefix="dexforge-bench-synth-"))
    sections = {
        "decompose": {"objects": args.objects},
        "contacts": {"push_samples": args.samples, "grasp_samples": 0, "modes": ["push"]},
        "synthesize": {"num_shards": 1, "configs_per_object": args.configs, "mcap_episodes": 0},
    }
    for stage in ("decompose", "contacts"):
        run_stage(RunSpec(stage, sections, data, REPO))
    configs = load_configs(sections, ["decompose", "contacts", "synthesize"])
    cfg = configs["synthesize"]
    up = {
        n: load_upstream(n, configs[n], data, stage_params_hash(n, configs))
        for n in ("decompose", "contacts")
    }
    contacts = synth.push_configs(up, cfg)
    objects = object_dirs(up["decompose"].shard_dirs)

    rows = []
    by_object: dict[str, list] = {}
    for i, c in enumerate(contacts):
        by_object.setdefault(c.object_id, []).append((i, c))
    for obj, items in by_object.items():
        wb = synth.Workbench(configs["contacts"], objects[obj] / "object.xml", cfg)
        raw_steps = raw_s = 0.0
        for i, c in items:  # raw limit: every attempted direction of the stage, same controls
            rng = synth.item_rng(cfg.seed, i)
            for _ in range(cfg.attempts):
                n, s = raw_rate(wb, c, synth.push_direction(c, cfg.direction_spread, rng))
                raw_steps += n
                raw_s += s
        t0 = time.perf_counter()
        out = [synth.synthesize_config(c, i, wb, cfg) for i, c in items]
        stage_s = time.perf_counter() - t0
        steps = sum(r["steps"] for r in out)
        accepted = sum(bool(r["episodes"]) for r in out)
        rows.append((obj, len(items), accepted, raw_steps / raw_s, steps / stage_s, steps, stage_s))

    print(
        f"{'object':<12}{'configs':>8}{'accepted':>9}{'raw steps/s':>13}{'stage steps/s':>15}"
        f"{'ratio':>7}"
    )
    for obj, n, acc, raw, st, _, _ in rows:
        print(f"{obj:<12}{n:>8}{acc:>9}{raw:>13,.0f}{st:>15,.0f}{st / raw:>7.2f}")
    tot_raw = np.average([r[3] for r in rows], weights=[r[5] for r in rows])
    tot_stage = sum(r[5] for r in rows) / sum(r[6] for r in rows)
    print(
        f"{'all':<12}{'':>8}{'':>9}{tot_raw:>13,.0f}{tot_stage:>15,.0f}"
        f"{tot_stage / tot_raw:>7.2f}   (stage / raw mj_step, 1 worker)"
    )

    timings = {}
    for workers in (1, 2):
        ex = SerialExecutor() if workers == 1 else LocalExecutor(workers)
        with ex:
            # warm-up run: starts the pool and builds each worker's per-object scenes, which a
            # long-running shard amortises; the timed run then measures steady-state throughput
            run_stage(RunSpec("synthesize", sections, data, REPO, force=True), ex)
            t0 = time.perf_counter()
            (rep,) = run_stage(RunSpec("synthesize", sections, data, REPO, force=True), ex)
            timings[workers] = (time.perf_counter() - t0, rep.manifest)
    print()
    print(f"{'workers':>8}{'wall s':>9}{'steps/s':>12}{'episodes':>10}{'episodes/s':>12}")
    for w, (secs, m) in timings.items():
        steps = m["summary"]["steps"]
        print(
            f"{w:>8}{secs:>9.2f}{steps / secs:>12,.0f}{m['counts']['episodes']:>10}"
            f"{m['counts']['episodes'] / secs:>12.2f}"
        )
    speedup = timings[1][0] / timings[2][0]
    print(f"2 workers / 1 worker: {speedup:.2f}x")
    m = timings[2][1]
    per_traj = timings[2][0] / max(1, m["counts"]["episodes"])
    scale = FULL_TRAJECTORIES * per_traj * (cfg.distance and 0.5 / cfg.distance)
    print(
        f"projected full profile ({FULL_TRAJECTORIES:,} trajectories, 0.5 m pushes): "
        f"{scale / 3600:,.1f} h on this 2-core machine, {scale / 500 / 3600:,.2f} h on 1,000 "
        "cores (linear scaling of the 2-worker rate)"
    )


if __name__ == "__main__":
    main()
