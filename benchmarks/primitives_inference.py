"""Benchmark of the primitive base policy's inference: CPU milliseconds per action on one core.

One action is one :meth:`stages.primitives.policy.FlowSkillPolicy.act` call on a two-observation
history: the flow ODE's ``sampler_steps`` Euler steps over the velocity MLP (batch 1) when the
policy replans, else the stored chunks' next action (a prediction every ``execute`` steps; the
stage's default, ``execute 2`` with temporal ensembling, is timed as the mean over its calls;
the variants with ``execute 1`` time one prediction per call, the worst step's cost). The
target (issue 27): <= 5 ms per action on one core, so composition can run the policies at the
50 Hz control rate. A trained checkpoint is timed when given
(``--policy data/primitives/shard-00000/policies/GraspBall``); otherwise networks of the
stage's default size and of a few variants, with normalizers fitted on random data (the time
does not depend on the weights). CPU time (``time.process_time``) is reported
beside wall time: the machine may be shared.

Run from the repository root:  python -m benchmarks.primitives_inference [--calls 300]
    [--policy PATH ...]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

from stages.primitives.policy import (  # noqa: E402
    FlowSkillPolicy,
    SkillFlowConfig,
    SkillFlowNet,
    load_policy,
)

# (name, network overrides, execute, temporal ensembling)
VARIANTS = (
    ("default, execute 2 + ensemble (stage)", {}, 2, True),
    ("execute 4, no ensemble", {}, 4, False),
    ("default, execute 1", {}, 1, False),
    ("sampler_steps 8", {"sampler_steps": 8}, 1, False),
    ("width 512", {"width": 512}, 1, False),
    ("horizon 16", {"horizon": 16}, 1, False),
)


def _fitted(cfg: SkillFlowConfig) -> SkillFlowNet:
    rng = np.random.default_rng(0)
    net = SkillFlowNet(cfg)
    net.fit_normalization(
        {
            "obs": rng.normal(size=(64, cfg.history, cfg.obs_dim)),
            "actions": rng.normal(size=(64, cfg.horizon, cfg.action_dim)),
        }
    )
    return net.eval()


def time_policy(policy: FlowSkillPolicy, calls: int) -> tuple[float, float, float]:
    """(mean CPU ms, p95 wall ms, mean wall ms) per action."""
    c = policy.net.config
    history = np.random.default_rng(1).normal(size=(c.history, c.obs_dim))
    for _ in range(20):  # warm-up
        policy.act(history)
    walls = []
    cpu0 = time.process_time()
    for _ in range(calls):
        t = time.perf_counter()
        policy.act(history)
        walls.append(time.perf_counter() - t)
    cpu = (time.process_time() - cpu0) / calls
    return 1e3 * cpu, 1e3 * float(np.percentile(walls, 95)), 1e3 * float(np.mean(walls))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=300)
    ap.add_argument("--policy", nargs="*", default=[], help="trained policy checkpoints")
    args = ap.parse_args()
    torch.set_num_threads(1)
    rows = []
    for path in args.policy:
        p = load_policy(path)
        rows.append((f"{p.skill} ({path})", p))
    for name, kw, execute, ensemble in VARIANTS:
        cfg = SkillFlowConfig(**kw)
        net = _fitted(cfg)
        rows.append((name, FlowSkillPolicy("bench", net, execute=execute, ensemble=ensemble)))
    print(f"one core (torch threads 1), {args.calls} calls each, batch 1; target <= 5 ms/action")
    print(
        f"{'policy':<40} {'params':>8} {'steps':>5} {'exec':>4} {'CPU ms':>7} {'wall ms':>8} "
        f"{'p95 ms':>7}"
    )
    for name, p in rows:
        c = p.net.config
        cpu, p95, wall = time_policy(p, args.calls)
        n = p.net.n_parameters()
        print(
            f"{name:<40} {n:>8d} {c.sampler_steps:>5d} {p.execute:>4d} {cpu:>7.3f} {wall:>8.3f} "
            f"{p95:>7.3f}"
        )


if __name__ == "__main__":
    main()
