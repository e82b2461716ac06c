"""Benchmark of the compose stage's PPO: wall and CPU time per 1M environment steps.

For each residual kind (the Task-A stabilizer, the Task-B residual, FullRes.) of one pair, on
the real upstream artifacts: the environment alone (residuals drawn as PPO's initial policy
draws them: the rate the learner cannot beat), then rsl-rl PPO training (the stage's code path,
:func:`stages.compose.ppo.train`) for a few iterations; per kind the table gives steps/s, wall
and CPU seconds per 1M environment steps, PPO's share of the CPU (1 - env-only CPU / training
CPU) and the ``full`` profile's projected cost (params.yaml ``profiles.full.compose`` and, for
the stabilizers, ``profiles.full.stabilize``: steps per residual times the residual count, at
the measured CPU rate; torch threads 1, as the stages run them). The Task-B residuals run with
``q_hold`` on the preserved joints here (no stabilizer alongside: its forward pass is a small
share of a step), so no stabilize artifact is needed. CPU time is this process's
(``time.process_time``): the figure to trust
on a loaded machine; wall time is shown beside it.

Run from the repository root:  python -m benchmarks.ppo --data /tmp/ppo/data
    [--pair GraspBall OpenDoor] [--kinds stabilizer task_b fullres] [--iterations 4]
    [--num-envs 16] [--steps 16]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import functools  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from pipeline.config import load_params  # noqa: E402
from pipeline.registry import get_stage, load_stage_package  # noqa: E402
from pipeline.upstream import load_configs, load_upstream, stage_params_hash  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def upstream_views(data_root: Path, profile: str = "default") -> tuple[dict, object, object]:
    """The compose stage's verified upstream views but the stabilize artifact, its config and
    the stabilize stage's (params.yaml's profile)."""
    load_stage_package()
    sections = load_params(REPO / "params.yaml", profile)
    names = [n for n in get_stage("compose").inputs if n != "stabilize"]
    configs = load_configs(sections, ["compose", "stabilize", *names])
    views = {}
    for name in names:
        views[name] = load_upstream(
            name, configs[name], data_root, stage_params_hash(name, configs)
        )
    return views, configs["compose"], configs["stabilize"]


def env_rate(make, steps: int, std: float) -> tuple[float, float]:
    """(wall s, CPU s) of ``steps`` env steps with residuals drawn as PPO's initial policy
    draws them (N(0, std), clipped)."""
    env = make()
    env.reset(0)
    rng = np.random.default_rng(0)
    n = env.num_envs
    w0, c0 = time.perf_counter(), time.process_time()
    for _ in range(max(1, steps // n)):
        env.step(np.clip(rng.normal(0.0, std, (n, env.act_dim)), -1, 1))
    return time.perf_counter() - w0, time.process_time() - c0


def main() -> None:
    from stages.compose.config import PER_SKILL, residual_env
    from stages.compose.envs import env_source, make_residual_env
    from stages.compose.ppo import train

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=REPO / "data")
    ap.add_argument("--pair", nargs=2, default=["GraspBall", "OpenDoor"])
    ap.add_argument(
        "--kinds",
        nargs="+",
        default=["stabilizer", "task_b", "fullres", "stabilizer_nofinger", "task_b_nofinger"],
    )
    ap.add_argument("--iterations", type=int, default=4)
    ap.add_argument("--num-envs", type=int, default=16)
    ap.add_argument("--steps", type=int, default=16, help="steps per env per iteration")
    args = ap.parse_args()
    upstream, cfg, stab = upstream_views(args.data)
    sections = load_params(REPO / "params.yaml", "full")
    full_cfgs = load_configs(sections, ["compose", "stabilize"])
    full, full_stab = full_cfgs["compose"], full_cfgs["stabilize"]
    env = residual_env(stab.env.beta, stab.env.episode_steps, stab.env.transition_steps, cfg.env)

    def ppo_of(compose, stabilize, kind):
        return stabilize.ppo if kind in PER_SKILL else compose.ppo(kind)

    a, b = args.pair
    load = os.getloadavg()
    print(f"machine: {os.cpu_count()} cores, load average {load[0]:.2f} {load[1]:.2f} (1, 5 min)")
    print(f"pair {a} + {b}; PPO {args.num_envs} envs x {args.steps} steps x {args.iterations} it")
    head = (
        f"{'kind':<19} {'obs':>4} {'act':>4} {'env st/s':>9} {'ppo st/s':>9} {'wall s/1M':>10} "
        f"{'CPU s/1M':>9} {'env CPU s/1M':>12} {'PPO CPU':>8} {'full M st':>10} "
        f"{'full CPU-h':>11} {'(env only)':>10}"
    )
    print(head)
    print("-" * len(head))
    total = np.zeros(3)
    for kind in args.kinds:
        base = ppo_of(cfg, stab, kind)
        ppo = base.__class__(
            **{
                **base.__dict__,
                "num_envs": args.num_envs,
                "num_steps_per_env": args.steps,
                "iterations": args.iterations,
                "checkpoint_every": args.iterations,
            }
        )
        src = env_source(kind, a, None if kind in PER_SKILL else b, cfg.task_b, upstream, env)
        make = functools.partial(make_residual_env, kind, src, ppo.num_envs)
        make()  # warm the per-process caches (scene, policies) out of the timings
        e_wall, e_cpu = env_rate(make, ppo.total_steps, ppo.init_std)
        with tempfile.TemporaryDirectory() as tmp:
            r = train(make, ppo, 0, Path(tmp))
        steps = ppo.total_steps
        per = 1e6 / steps
        fp = ppo_of(full, full_stab, kind)
        count = len(full.task_a) * (1 if kind in PER_SKILL else len(full.task_b))
        full_steps = fp.total_steps * count
        cpu_h = r.cpu_s * per * full_steps / 1e6 / 3600
        env_h = e_cpu * per * full_steps / 1e6 / 3600
        total += np.array([full_steps / 1e6, cpu_h, env_h])
        print(
            f"{kind:<19} {r.obs_dim:>4} {r.act_dim:>4} {steps / e_wall:>9.0f} "
            f"{steps / r.wall_s:>9.0f} {r.wall_s * per:>10.0f} {r.cpu_s * per:>9.0f} "
            f"{e_cpu * per:>12.0f} {1 - e_cpu / r.cpu_s:>8.0%} {full_steps / 1e6:>10.1f} "
            f"{cpu_h:>11.1f} {env_h:>10.1f}"
        )
    print(
        f"{'all (full profile)':<19} {'':>4} {'':>4} {'':>9} {'':>9} {'':>10} {'':>9} {'':>12} "
        f"{'':>8} {total[0]:>10.1f} {total[1]:>11.1f} {total[2]:>10.1f}"
    )
    print(
        "full CPU-h: at the measured training rate (PPO overhead at this batch size: an upper "
        "bound); (env only): at the environment's own rate (the lower bound at rsl-rl's 4096 "
        "envs, where the update amortizes)"
    )


if __name__ == "__main__":
    main()
