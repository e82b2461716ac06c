"""Benchmark of the composite environments (issue 28): physics steps per second per worker
against the raw ``mj_step`` rate of the same scene in the same run.

One pair's composite scene (Task-A object + Task-B fixture) and ``--envs`` environments, each
restored from a held state of the upstream library (the same contact load: a held object),
measured in CPU-seconds (``time.process_time``; the machine is shared):

* **raw**: ``mj_step(model, data, nstep)`` per environment, holding ``q_hold``, nothing else;
* **env (no base policy)**: :class:`~stages.compose.residual_envs.StabilizerEnv` with a zero
  residual (disturbances, synthesis, observations, rewards, auto-resets);
* **env (frozen base policy)**: :class:`~stages.compose.task_b_env.TaskBResidualEnv` with a
  zero residual (the frozen Task-B flow policy in every step, batched; resets run the
  transition, counted as physics steps too);
* **2 workers**: the no-policy environment in 2 processes at once against 1 process, wall
  time from a common start (a barrier after the scene builds), and raw ``mj_step`` of the same
  scene the same way: the ratio the issue targets, beside the machine's own 2-process scaling,
  which bounds it (on a loaded machine both are bounded by the free cores);

``--geometry`` prints instead, per pair, how often the fixture (its pose range's corners)
touches the held hand or object when placed at the Task-A pose vs at Task B's start wrist (the
measurement behind the runtime's placement at the transition's end). Then, with
``--rollouts``, the CPU-seconds per composite rollout of the runtime
(:func:`~stages.compose.runtime.run_composite`, rows Frozen and Decomp., default settings).
The ratio column is each row's rate over the raw rate of the same run.

Run from the repository root (``--data``: a copy of a default run's data directory):
    python -m benchmarks.compose_env --data /tmp/me/data [--pair GraspBall+PushButton]
        [--envs 16] [--steps 100] [--rollouts 4] [--geometry]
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


def _raw(world, envs: int, steps: int) -> tuple[int, float]:
    from stages.compose.vec_env import CompositeVecEnv

    pool = CompositeVecEnv(world, envs)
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
    world, _ = _world(Path(data), pair, policies=False)
    run = {"raw": _raw, "env": _stabilizer}[case]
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
    ap.add_argument("--rollouts", type=int, default=0)
    ap.add_argument("--no-workers", action="store_true")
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
    rows = []
    n, cpu = _raw(world, args.envs, args.steps)
    raw = n / cpu
    rows.append(("raw mj_step (held states, q_hold)", n, cpu, raw))
    n, cpu = _stabilizer(world, args.envs, args.steps)
    rows.append(("env, no base policy (StabilizerEnv)", n, cpu, n / cpu))
    n, cpu = _task_b(world, args.envs, args.steps)
    rows.append(("env, frozen base policy (TaskBResidualEnv)", n, cpu, n / cpu))
    print(f"\n{'case':46s} {'phys steps':>10s} {'CPU s':>8s} {'steps/CPU-s':>12s} {'x raw':>6s}")
    for name, n, cpu, rate in rows:
        print(f"{name:46s} {n:10d} {cpu:8.2f} {rate:12.0f} {rate / raw:6.2f}")
    if not args.no_workers:
        # the environment against raw mj_step of the same scene in the same processes: the
        # machine's own 2-process scaling (shared caches, memory, a VM's vCPUs) bounds both
        print(
            f"\n{'case':5s} {'workers':>7s} {'phys steps':>10s} {'wall s':>8s} {'CPU s':>8s} "
            f"{'steps/wall-s':>13s} {'x 1 worker':>10s}"
        )
        scaling = {}
        for case in ("raw", "env"):
            base = None
            for k in (1, 2):
                n, cpu, wall = _workers(case, args.data, args.pair, args.envs, args.steps, k)
                rate = n / wall
                base = base or rate
                scaling[case] = rate / base
                print(
                    f"{case:5s} {k:7d} {n:10d} {wall:8.2f} {cpu:8.2f} {rate:13.0f} "
                    f"{rate / base:10.2f}"
                )
        print(
            f"2 workers / 1 worker (wall): env {scaling['env']:.2f}x, raw mj_step "
            f"{scaling['raw']:.2f}x; env's scaling over raw's {scaling['env'] / scaling['raw']:.2f}"
        )
    if args.rollouts:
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
