"""Benchmark of the policy networks on CPU: action-chunk latency and training throughput.

Latency of one re-plan (batch 1): TaFo-Net's force forecast plus DexMove-Policy's flow sampler
with K = 1, 4, 10 steps, at the default (paper-shaped, CPU-small) configs. The target is
re-planning at 10 Hz on one core, so the table shows each latency as a fraction of the 100 ms
budget and as a ratio to the K = 1 chunk measured in the same run. Training throughput is
samples per second of one AdamW step at batch 64.

Usage (from the repository root):
    python -m benchmarks.policy [--threads 1] [--reps 50] [--train-steps 10]
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import numpy as np
import torch

from stages.policies import (
    ContactPolicy,
    ContactPolicyConfig,
    DexMoveConfig,
    DexMovePolicy,
    TaFoNet,
    TaFoNetConfig,
    TrainConfig,
    Trainer,
)

BUDGET_S = 0.1  # 10 Hz re-planning


def random_arrays(spec: dict[str, tuple[int, ...]], n: int, seed: int) -> dict[str, np.ndarray]:
    """Random arrays of the model's batch shapes (throughput does not depend on the values)."""
    rng = np.random.default_rng(seed)
    out = {k: rng.normal(size=(n, *s)).astype(np.float32) for k, s in spec.items()}
    for key in ("contacts",):
        if key in out:
            out[key] = (out[key] > 0).astype(np.float32)
    if "tactile" in out:
        out["tactile"][..., 0] = np.abs(out["tactile"][..., 0]) * 1e-3
        out["tactile"][..., 3] = out["tactile"][..., 0] > 5e-4
    return out


def median_time(fn: Callable[[], object], reps: int, warmup: int = 3) -> float:
    """Median wall time of ``fn`` [s]."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    parser.add_argument("--reps", type=int, default=50, help="timed repetitions per row")
    parser.add_argument("--train-steps", type=int, default=10, help="timed training steps")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    k = np.arange(33) + 0.5
    markers = (
        0.008 * np.sqrt(k / 33)[:, None] * np.stack([np.cos(k * 2.39996), np.sin(k * 2.39996)], -1)
    )
    tafo = TaFoNet(TaFoNetConfig(), markers)
    policy = DexMovePolicy(DexMoveConfig(wrist_rotation="world"))  # the train stage's default
    contact = ContactPolicy(ContactPolicyConfig())
    models = {"tafonet": tafo, "dexmove": policy, "contact": contact}
    data = {name: random_arrays(m.batch_spec(), 256, seed=1) for name, m in models.items()}
    for name, m in models.items():
        m.fit_normalization(data[name])
        m.eval()

    h = tafo.config.history
    td = {k: torch.from_numpy(v[:1]) for k, v in data["tafonet"].items()}
    pd = {k: torch.from_numpy(v[:1]) for k, v in data["dexmove"].items()}
    cd = {k: torch.from_numpy(v[:1]) for k, v in data["contact"].items()}
    gen = torch.Generator().manual_seed(0)

    def chunk(steps: int, method: str = "euler") -> Callable[[], object]:
        def run() -> object:
            forces = tafo.predict(td["tactile"][:, :h], td["object_pose"], td["goal"]).forces
            return policy.sample(dict(pd, desired_forces=forces), steps, method, gen)

        return run

    rows = [
        (
            "tafonet forecast only",
            median_time(
                lambda: tafo.predict(td["tactile"][:, :h], td["object_pose"], td["goal"]), args.reps
            ),
        )
    ]
    for steps, method in ((1, "euler"), (4, "euler"), (10, "euler"), (4, "heun")):
        rows.append(
            (
                f"chunk: tafonet + dexmove K={steps} {method}",
                median_time(chunk(steps, method), args.reps),
            )
        )
    rows.append(
        (
            "contact policy K=10 euler",
            median_time(lambda: contact.sample(cd, 10, "euler", gen), args.reps),
        )
    )
    base = rows[1][1]

    print(
        f"torch {torch.__version__}, threads={torch.get_num_threads()}, "
        f"params: tafonet {tafo.n_parameters():,}, dexmove {policy.n_parameters():,}, "
        f"contact {contact.n_parameters():,}"
    )
    print()
    print(
        f"| {'inference (batch 1)':<38} | {'latency [ms]':>12} | {'vs K=1':>7} | {'of 100 ms':>9} |"
    )
    print(f"|{'-' * 40}|{'-' * 13}:|{'-' * 8}:|{'-' * 10}:|")
    for name, t in rows:
        print(f"| {name:<38} | {1e3 * t:>12.2f} | {t / base:>7.2f} | {t / BUDGET_S:>9.1%} |")

    print()
    print(f"| {'training (batch 64, AdamW)':<38} | {'step [ms]':>12} | {'samples/s':>9} |")
    print(f"|{'-' * 40}|{'-' * 13}:|{'-' * 10}:|")
    for name, m in models.items():
        cfg = TrainConfig(steps=10_000, batch_size=64, lr=1e-4, seed=0)
        trainer = Trainer(m, data[name], cfg)
        trainer.train_step()  # warm-up
        t0 = time.perf_counter()
        for _ in range(args.train_steps):
            trainer.train_step()
        step = (time.perf_counter() - t0) / args.train_steps
        print(f"| {name:<38} | {1e3 * step:>12.1f} | {64 / step:>9.0f} |")
    ok = all(t < BUDGET_S for name, t in rows if "K=10 euler" in name and "chunk" in name)
    print()
    print(f"10 Hz re-planning with K=10 on {args.threads} thread(s): {'yes' if ok else 'NO'}")


if __name__ == "__main__":
    main()
