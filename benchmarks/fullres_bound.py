"""Can a FullRes. residual keep the grasp at all? The β bound of the unmasked baseline (issue 28).

FullRes. (the paper's "unmasked residual learning") lets the frozen Task-B policy write every
dimension and adds a bounded residual ``a_B + β ⊙ u`` on all 28. The Task-B policy was trained on
an empty hand, so on the fingers that hold the object it commands its own poses; a residual can
pull a finger at most ``β_fingers`` back toward ``q_hold``. This benchmark measures, in the
compose stage's own FullRes. training environment (:class:`stages.compose.task_b_env.
TaskBResidualEnv` with ``full=True``), on the pair's held states and fixture poses:

- how far the frozen Task-B action is from ``q_hold`` on the joints the pair's mask preserves
  (per step, the largest joint gap; the share of steps where it exceeds ``β_fingers``);
- the outcomes of three scripted residuals (no learning): ``zero`` (u = 0: Task B alone on
  every dimension), ``hold`` (u pulls every preserved joint toward ``q_hold`` as far as β allows,
  0 elsewhere: the best any residual within the bound can do for the grasp without giving up
  Task B's wrist and released fingers) and the same ``hold`` with wider ``β_fingers``
  (``--wide``; 3.2 rad reaches ``q_hold`` from anywhere in the joint range, which makes
  ``hold`` nearly the Decomp. row: ``q_hold`` on the preserved joints, Task B on the rest, but
  FullRes.'s unmasked transition, which does not open the released fingers).

If ``hold`` at the trained β still drops the object in most episodes while ``hold`` at the wide
bound keeps it, the bound, not PPO's step budget, is what caps FullRes. in this harness.

Usage::

    python -m benchmarks.fullres_bound --data /tmp/study28/data --episodes 16
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402

PAIRS = [
    f"{a}+{b}"
    for a in ("GraspBall", "PickStick", "PickCan", "PourMug")
    for b in ("OpenDoor", "PushButton", "OpenMicrowave", "TurnOnSwitch")
]


def _hold_residual(env, beta_fingers: float) -> np.ndarray:
    """u that moves each preserved joint of the Task-B action toward q_hold, within β."""
    p = env.pool
    u = np.zeros((env.num_envs, env.act_dim))
    j = 6 + p.preserved  # action dims == residual dims (full: all 28)
    gap = p.q_hold[:, j] - env.a_b[:, j]
    u[:, j] = np.clip(gap / beta_fingers, -1.0, 1.0)
    return u


def run_pair(data: Path, pair: str, episodes: int, seed: int, wide, env_cfg) -> list[dict]:
    from compose_env import _world

    from stages.compose.acting import ResidualBounds
    from stages.compose.task_b_env import TaskBResidualEnv

    world, _ = _world(data, pair)
    rows = []
    trained = env_cfg.get("beta_fingers_full", env_cfg["beta_fingers"])
    wider = [w for w in wide if w != trained]  # the trained bound's hold row is already there
    for policy, beta_f in [("zero", trained), ("hold", trained)] + [("hold", w) for w in wider]:
        bounds = ResidualBounds(
            0.15,
            env_cfg["beta_wrist_translation"],
            env_cfg["beta_wrist_rotation"],
            fingers=beta_f,
            fingers_full=beta_f,  # FullRes.'s (full=True below)
        )
        env = TaskBResidualEnv(
            world,
            num_envs=8,
            full=True,
            bounds=bounds,
            max_episode_steps=env_cfg["task_b_episode_steps"] or None,
            transition_steps=env_cfg["transition_steps"],
        )
        t0 = time.process_time()
        env.reset(seed)
        done = np.zeros(env.num_envs, dtype=int)
        out = {"success": 0, "dropped": 0, "timeout": 0}
        gaps = []
        while done.min() < episodes // env.num_envs:
            j = 6 + env.pool.preserved
            gaps.append(np.abs(env.a_b[:, j] - env.pool.q_hold[:, j]).max(axis=1))
            u = np.zeros((env.num_envs, env.act_dim))
            if policy == "hold":
                u = _hold_residual(env, beta_f)
            r = env.step(u)
            for i in np.flatnonzero(r.terminated | r.truncated):
                if done[i] >= episodes // env.num_envs:
                    continue
                done[i] += 1
                if r.info["success"][i]:
                    out["success"] += 1
                elif r.terminated[i]:
                    out["dropped"] += 1
                else:
                    out["timeout"] += 1
        g = np.concatenate(gaps)
        rows.append(
            {
                "pair": pair,
                "mask": world.mask.mask,
                "policy": policy,
                "beta_fingers": beta_f,
                "n": int(done.sum()),
                **out,
                "gap_median": float(np.median(g)),
                "gap_p90": float(np.quantile(g, 0.9)),
                "over_beta": float(np.mean(g > beta_f)),
                "cpu_s": time.process_time() - t0,
            }
        )
        print(_line(rows[-1]), flush=True)
    return rows


def _line(r: dict) -> str:
    return (
        f"| {r['pair']} | {r['mask']} | {r['policy']} | {r['beta_fingers']:.2f} | {r['n']} | "
        f"{r['success']} | {r['dropped']} | {r['timeout']} | {r['gap_median']:.2f} | "
        f"{r['gap_p90']:.2f} | {100 * r['over_beta']:.0f} | {r['cpu_s']:.0f} |"
    )


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True, help="a data tree with compose's inputs")
    ap.add_argument("--pairs", nargs="+", default=PAIRS)
    ap.add_argument("--episodes", type=int, default=16, help="per pair and policy (x8 envs)")
    ap.add_argument("--seed", type=int, default=777, help="a development stream, not evaluation")
    ap.add_argument(
        "--wide", type=float, nargs="+", default=[0.5, 1.0, 3.2], help="wider β_fingers [rad]"
    )
    ap.add_argument("--out", type=Path, help="write the rows as JSON")
    args = ap.parse_args(argv)
    manifest = args.data / "compose" / "shard-00000" / "manifest.json"
    if not manifest.is_file():
        sys.exit(f"{manifest} not found: --data must hold a compose artifact (its env settings)")
    env_cfg = json.loads(manifest.read_text())["params"]["compose"]["env"]
    print(
        "| pair | mask | residual | β_fingers | episodes | success | dropped | timeout | "
        "gap median [rad] | gap p90 | steps gap > β % | CPU s |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    rows = []
    for pair in args.pairs:
        rows += run_pair(args.data, pair, args.episodes, args.seed, args.wide, env_cfg)
    if args.out:
        args.out.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
