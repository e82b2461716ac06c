"""Benchmark of the composite environments (issue 28): physics steps per second per worker
against the raw ``mj_step`` rate of the same scene in the same run.

One pair's composite scene (Task-A object + Task-B fixture) and ``--envs`` environments, each
restored from a held state of the upstream library (the same contact load: a held object),
measured in CPU-seconds (``time.process_time``; the machine is shared):

* **raw**: ``mj_step(model, data, nstep)`` per environment, holding ``q_hold``, nothing else
  (the held scene settles, so its contact load falls as it runs: a baseline easier than any
  moving episode);
* **replay** (the physical limit of the same work): every ``mj_step`` call an environment made,
  replayed bare, in a tight loop: the state before the call (``mj_getState``,
  ``mjSTATE_INTEGRATION``: positions, velocities, controls, applied forces, warm start) and the
  fixture's pose set on a spare model/data pair, then the same ``mj_step``; only the steps are
  timed, and each replayed step is checked bit-identical to the environment's (the table says
  so). The environment's rate over its own replay's is the overhead of everything but physics;
* **env (no base policy)**: :class:`~stages.compose.residual_envs.StabilizerEnv` with a zero
  residual (disturbances, synthesis, observations, rewards, auto-resets);
* **env (frozen base policy)**: :class:`~stages.compose.task_b_env.TaskBResidualEnv` with a
  zero residual (the frozen Task-B flow policy in every step, batched; resets run the
  transition, counted as physics steps too);
* **2 workers**: the no-policy environment in 2 processes at once against 1 process, wall
  time from a common start (a barrier after the scene builds), and raw ``mj_step`` and the
  environment's replay the same way: the ratio the issue targets, beside the machine's own
  2-process scaling, which bounds it (on a loaded machine both are bounded by the free cores);
  ``--worker-cases`` picks the cases (``taskb``: the Task-B environment, frozen policy in),
  ``--worker-repeats`` how many times each runs in turn (the summary is the median);

The VM's speed per core drifts by 2x within seconds, so ``--rounds R`` interleaves the cases:
each round runs raw, then each environment for ``--steps`` control steps followed at once by
its replay; the table pools the rounds and gives the median of the per-round ratios.

``--geometry`` prints instead, per pair, how often the fixture (its pose range's corners)
touches the held hand or object when placed at the Task-A pose vs at Task B's start wrist (the
measurement behind the runtime's placement at the transition's end). Then, with
``--rollouts``, the CPU-seconds per composite rollout of the runtime
(:func:`~stages.compose.runtime.run_composite`, rows Frozen and Decomp., default settings).
The ratio column is each row's rate over the raw rate of the same run.

Run from the repository root (``--data``: a copy of a default run's data directory):
    python -m benchmarks.compose_env --data /tmp/me/data [--pair GraspBall+PushButton]
        [--envs 16] [--steps 100] [--rounds 6] [--rollouts 4] [--geometry]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import multiprocessing as mp  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

from benchmarks.mj_replay import Case  # noqa: E402


def _world(data: Path, pair: str, policies: bool = True):
    """The pair's inputs from a data directory (configs from the release shard's manifest)."""
    from pipeline.registry import load_stage_package
    from pipeline.upstream import load_configs
    from stages.compose.vec_env import load_pair
    from stages.decompose.reader import object_dirs

    load_stage_package()
    params = json.loads((data / "release" / "shard-00000" / "manifest.json").read_text())["params"]
    cfgs = load_configs(params, ["contacts", "primitives", "release"])
    source = cfgs["release"].held_source
    held = data / {"policy": "held_policy", "ik": "held_states"}[source]
    task_a, task_b = pair.split("+")
    world = load_pair(
        task_a,
        task_b,
        scene_cfg=cfgs["contacts"].scene,
        object_dirs=object_dirs(sorted((data / "decompose").glob("shard-*"))),
        held_dirs=sorted(held.glob("shard-*")),
        held_source=source,
        release_gathered=data / "release" / "gathered",
        primitives_dirs=sorted((data / "primitives").glob("shard-*")) if policies else None,
    )
    return world, cfgs["primitives"]


def _raw(world, envs: int, steps: int, pool=None) -> tuple[int, float]:
    from stages.compose.vec_env import CompositeVecEnv

    pool = pool or CompositeVecEnv(world, envs)
    for i in range(envs):
        pool.restore(i, i % world.library.size)
        pool.apply([i], pool.q_hold[i][None])
    t0 = time.process_time()
    for _ in range(steps):
        for m, d in zip(pool.models, pool.datas, strict=True):
            mujoco.mj_step(m, d, nstep=pool.n_sub)
    return steps * envs * pool.n_sub, time.process_time() - t0


def _counted(env) -> list[int]:
    """Count the physics steps an environment's pool takes."""
    pool, count, step = env.pool, [0], env.pool.step

    def counting(rows):
        count[0] += len(rows) * pool.n_sub
        step(rows)

    pool.step = counting
    return count


def _run_env(env, steps: int) -> tuple[int, float]:
    count = _counted(env)
    env.reset(0)
    count[0] = 0  # reset's transition steps are not part of the timed loop
    zero = np.zeros((env.num_envs, env.act_dim))
    t0 = time.process_time()
    for _ in range(steps):
        env.step(zero)
    return count[0], time.process_time() - t0


def _stabilizer(world, envs: int, steps: int) -> tuple[int, float]:
    from stages.compose.residual_envs import StabilizerEnv

    return _run_env(StabilizerEnv(world, envs), steps)


def _task_b(world, envs: int, steps: int) -> tuple[int, float]:
    from stages.compose.task_b_env import TaskBResidualEnv

    return _run_env(TaskBResidualEnv(world, envs), steps)


def _worker(case: str, data: str, pair: str, envs: int, steps: int, barrier, queue) -> None:
    """One process: build the scene, warm up, wait for the others, then time ``case``."""
    torch.set_num_threads(1)
    world, _ = _world(Path(data), pair, policies=case == "taskb")
    if case == "replay":  # record the environment's steps untimed, then time their replay
        from stages.compose.residual_envs import StabilizerEnv

        env = Case(StabilizerEnv(world, envs))
        env.run(steps)

        def run(world, envs, steps):
            return env.replay()[:2]
    else:
        run = {"raw": _raw, "env": _stabilizer, "taskb": _task_b}[case]
    run(world, 1, 1)  # warm up: first-step allocations
    barrier.wait()  # every process starts its timed loop together (loading is not timed)
    t0 = time.time()
    n, cpu = run(world, envs, steps)
    queue.put((n, cpu, t0, time.time()))


def _workers(case: str, data, pair, envs, steps, k: int) -> tuple[int, float, float]:
    """``k`` processes of ``case`` at once: physics steps, CPU-s, and the wall time from the
    first timed loop's start to the last one's end."""
    ctx = mp.get_context("spawn")
    barrier, queue = ctx.Barrier(k), ctx.Queue()
    procs = [
        ctx.Process(target=_worker, args=(case, str(data), pair, envs, steps, barrier, queue))
        for _ in range(k)
    ]
    for p in procs:
        p.start()
    out = [queue.get() for _ in procs]
    for p in procs:
        p.join()
    wall = max(o[3] for o in out) - min(o[2] for o in out)
    return sum(o[0] for o in out), sum(o[1] for o in out), wall


def _geometry(data: Path, states: int = 4) -> None:
    """Per pair: of the fixture's 8 pose-range corners x ``states`` held states, how many
    touch the hand or object when placed at the held (Task-A) pose, how many at the end of
    the transition (Task B's start wrist, where the runtime places it), and how many
    transitions end without the object (q_hold on every preserved finger, no stabilizer)."""
    from stages.compose.vec_env import CompositeVecEnv
    from stages.primitives.task_b import SKILL_FIXTURES

    print(
        f"\n{'pair':28s} {'mask':>5s} {'trials':>6s} {'touch@held':>10s} "
        f"{'touch@start':>11s} {'dropped':>7s}"
    )
    for task_a in ("GraspBall", "PickStick", "PickCan", "PourMug"):
        for task_b in SKILL_FIXTURES:
            world, _ = _world(data, f"{task_a}+{task_b}", policies=False)
            pool, cs = CompositeVecEnv(world, 1), world.scene
            held = start = dropped = n = 0
            step = max(1, world.library.size // states)
            for k in range(0, world.library.size, step)[:states]:
                for pose in cs.fixture.poses.corners():
                    n += 1
                    pool.restore(0, k)
                    pool.place_fixture(0, pose)
                    held += bool(cs.fixture_touches(pool.datas[0]))
                    pool.restore(0, k)
                    pool.begin_transition(0)
                    for t in range(25):
                        pool.apply([0], pool.transition_action(0, (t + 1) / 25)[None])
                        pool.step([0])
                    pool.place_fixture(0, pose)
                    start += bool(cs.fixture_touches(pool.datas[0]))
                    dropped += not pool.retained(0)
            print(
                f"{task_a + '+' + task_b:28s} {world.mask.mask:>5s} {n:6d} {held:10d} "
                f"{start:11d} {dropped:7d}"
            )


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=Path("data"))
    ap.add_argument("--pair", default="GraspBall+PushButton")
    ap.add_argument("--envs", type=int, default=16)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument(
        "--rounds", type=int, default=6, help="interleaved rounds of the cases (0: none)"
    )
    ap.add_argument("--rollouts", type=int, default=0)
    ap.add_argument("--no-workers", action="store_true")
    ap.add_argument("--worker-repeats", type=int, default=3, help="2-worker runs per case")
    ap.add_argument(
        "--worker-cases",
        nargs="+",
        choices=("raw", "replay", "env", "taskb"),
        default=["raw", "replay", "env"],
        help="the 1- and 2-process cases (env: the stabilizer environment, its replay: replay; "
        "taskb: the Task-B environment with the frozen policy)",
    )
    ap.add_argument("--geometry", action="store_true", help="only the fixture placement table")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    if args.geometry:
        _geometry(args.data)
        return
    world, prim_cfg = _world(args.data, args.pair)
    print(
        f"pair {args.pair}, {args.envs} envs, {args.steps} control steps, load avg "
        f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores"
    )
    if args.rounds:
        _rounds(world, args)
    if not args.no_workers:
        _scaling(args)
    if args.rollouts:
        _rollouts(world, prim_cfg, args)


def _rounds(world, args) -> None:
    """The interleaved rounds of one process (module docstring) and their table."""
    from stages.compose.residual_envs import StabilizerEnv
    from stages.compose.task_b_env import TaskBResidualEnv
    from stages.compose.vec_env import CompositeVecEnv

    raw_pool = CompositeVecEnv(world, args.envs)
    cases = {
        "stabilizer": Case(StabilizerEnv(world, args.envs)),
        "Task B": Case(TaskBResidualEnv(world, args.envs)),
    }
    names = ["raw"] + [c for name in cases for c in (name, name + " replay")]
    pooled = {k: [0, 0.0] for k in names}
    ratios = {k: [] for k in ("stabilizer/raw", "stabilizer/replay", "Task B/raw", "Task B/replay")}
    wrong = 0
    print(f"\n{'round':>5s} " + " ".join(f"{k:>15s}" for k in names) + "   (steps/CPU-s)")
    for r in range(args.rounds):
        rates = {}
        n, cpu = _raw(world, args.envs, args.steps, raw_pool)
        rates["raw"] = n / cpu
        pooled["raw"][0] += n
        pooled["raw"][1] += cpu
        for name, case in cases.items():
            ran, replayed = case.run(args.steps), case.replay()
            wrong += replayed[2]
            for key, (n, cpu) in ((name, ran), (name + " replay", replayed[:2])):
                rates[key] = n / cpu
                pooled[key][0] += n
                pooled[key][1] += cpu
            ratios[name + "/raw"].append(rates[name] / rates["raw"])
            ratios[name + "/replay"].append(rates[name] / rates[name + " replay"])
        print(f"{r:5d} " + " ".join(f"{rates[k]:15.0f}" for k in names))
    rate = {k: n / cpu for k, (n, cpu) in pooled.items()}
    print(
        f"\n{'case':46s} {'phys steps':>10s} {'CPU s':>8s} {'steps/CPU-s':>12s} "
        f"{'x raw':>6s} {'x replay':>8s} {'median x replay':>15s}"
    )
    label = {
        "raw": "raw mj_step (held states, q_hold)",
        "stabilizer": "env, no base policy (StabilizerEnv)",
        "stabilizer replay": "  its mj_step calls replayed bare",
        "Task B": "env, frozen base policy (TaskBResidualEnv)",
        "Task B replay": "  its mj_step calls replayed bare",
    }
    for k in names:
        n, cpu = pooled[k]
        base = k in cases and rate[k + " replay"]
        rep = f"{rate[k] / base:8.2f}" if base else f"{'':8s}"
        med = f"{np.median(ratios[k + '/replay']):15.2f}" if base else ""
        x_raw = rate[k] / rate["raw"]
        print(f"{label[k]:46s} {n:10d} {cpu:8.2f} {rate[k]:12.0f} {x_raw:6.2f} {rep} {med}")
    print(
        f"replayed steps bit-identical to the environments': {'yes' if wrong == 0 else 'NO'} "
        f"({wrong} differ); the environments' times include the recording (2 mj_getState "
        "per environment step)"
    )


def _scaling(args) -> None:
    """1 and 2 processes of raw ``mj_step``, the environment's replay and the environment,
    ``--worker-repeats`` times in turn (the VM drifts); the summary is the median per case."""
    # the environment against raw mj_step of the same scene in the same processes: the
    # machine's own 2-process scaling (shared caches, memory, a VM's vCPUs) bounds both
    print(
        f"\n{'case':6s} {'repeat':>6s} {'workers':>7s} {'phys steps':>10s} {'wall s':>8s} "
        f"{'CPU s':>8s} {'steps/wall-s':>13s} {'x 1 worker':>10s}"
    )
    scaling: dict[str, list[float]] = {c: [] for c in args.worker_cases}
    for rep in range(args.worker_repeats):
        for case in scaling:
            base = None
            for k in (1, 2):
                n, cpu, wall = _workers(case, args.data, args.pair, args.envs, args.steps, k)
                rate = n / wall
                base = base or rate
                print(
                    f"{case:6s} {rep:6d} {k:7d} {n:10d} {wall:8.2f} {cpu:8.2f} {rate:13.0f} "
                    f"{rate / base:10.2f}"
                )
            scaling[case].append(rate / base)
    med = {k: float(np.median(v)) for k, v in scaling.items()}
    print(
        f"2 workers / 1 worker (wall), median of {args.worker_repeats}: "
        + ", ".join(f"{k} {v:.2f}x" for k, v in med.items())
        + (
            ""
            if "raw" not in med
            else "; over raw's: "
            + ", ".join(f"{k} {v / med['raw']:.2f}" for k, v in med.items() if k != "raw")
        )
    )


def _rollouts(world, prim_cfg, args) -> None:
    """CPU-s per composite rollout of the runtime, rows Frozen and Decomp."""
    from stages.compose.runtime import run_composite

    print(f"\n{'method':10s} {'rollouts':>8s} {'CPU s/rollout':>14s} {'success':>8s}")
    for method in ("Frozen", "Decomp."):
        t0 = time.process_time()
        recs = run_composite(
            world, method, list(range(args.rollouts)), 0, prim_cfg, num_envs=args.envs
        )
        cpu = (time.process_time() - t0) / args.rollouts
        ok = np.mean([r["success"] for r in recs])
        print(f"{method:10s} {args.rollouts:8d} {cpu:14.2f} {ok:8.2f}")


if __name__ == "__main__":
    main()
