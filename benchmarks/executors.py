"""Executor throughput: one stage run serially, on the local pool (1, 2 workers) and on Ray.

Usage (from the repository root, the ``[ray]`` extra installed):

    python benchmarks/executors.py                       # decompose, 6 procedural objects
    python benchmarks/executors.py --objects box ball --repeats 1
    python benchmarks/executors.py --sleep-items 40           # the executors' own overhead

Every configuration runs the same stage into a fresh artifact root (no content-cache hits) in
this process: ``serial`` (SerialExecutor), ``pool-1`` / ``pool-2`` (LocalExecutor with 1 and 2
worker processes) and ``ray-2`` (RayExecutor on a loopback Ray cluster of 2 CPUs started here,
tests/pipeline/ray_cluster.py: one node, or ``--ray-nodes 2`` two nodes of 1 CPU). Each
executor runs the stage twice: ``cold`` (a fresh executor: worker start and imports included,
as one CLI invocation) and ``warm`` (the same executor again: per-item cost only). The table
gives wall seconds (best of ``--repeats``), the items' summed seconds, items/s, and Ray's
overhead per item against the local pool at 2 workers (target: Ray <= 10 % slower warm, on
items of >= 0.1 s). The shards' artifact ids must agree across every configuration; the run
fails otherwise. The machine's load average is printed: timings from a shared machine are only
comparable within one run.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from pipeline import artifacts  # noqa: E402
from pipeline.executors import LocalExecutor, SerialExecutor  # noqa: E402
from pipeline.runner import RunSpec, run_stage  # noqa: E402
from tests.settings import fast  # noqa: E402

DEFAULT_OBJECTS = ["can_small", "box", "ball", "stick", "brick", "book"]


def _run(executor, stage: str, sections: dict, data: Path) -> tuple[float, float, dict]:
    """Wall seconds, summed item seconds and artifact ids of one run of the stage."""
    t0 = time.perf_counter()
    reports = run_stage(RunSpec(stage, sections, data, REPO), executor)
    wall = time.perf_counter() - t0
    item_s = sum(r.manifest["timings"]["item_s"] for r in reports)
    ids = {m["shard"]["index"]: m["artifact_id"] for m in artifacts.verify_tree(data / stage)}
    return wall, item_s, ids


def _measure(name, make, stage, sections, root: Path, repeats: int) -> dict:
    best: dict[str, tuple[float, float]] = {}
    ids = None
    for rep in range(repeats):
        with make() as ex:
            for phase in ("cold", "warm"):
                data = root / f"{name}-{rep}-{phase}"
                wall, item_s, got = _run(ex, stage, sections, data)
                if ids is not None and got != ids:
                    raise SystemExit(f"{name} {phase}: artifact ids differ from the first run")
                ids = got
                if phase not in best or wall < best[phase][0]:
                    best[phase] = (wall, item_s)
        print(f"# {name} repeat {rep}: cold {best['cold'][0]:.2f} s", file=sys.stderr)
    return {"best": best, "ids": ids}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--objects", nargs="+", default=DEFAULT_OBJECTS)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--shards", type=int, default=2)
    ap.add_argument(
        "--sleep-items",
        type=int,
        default=0,
        metavar="N",
        help="instead of decompose: N items that each sleep --item-s (the toy stage of the "
        "tests): the executors' own overhead, free of CPU contention",
    )
    ap.add_argument("--item-s", type=float, default=0.15)
    ap.add_argument(
        "--ray-nodes",
        type=int,
        default=1,
        choices=(1, 2),
        help="the Ray cluster: 1 node of 2 CPUs, or 2 nodes (2 raylets) of 1 CPU",
    )
    args = ap.parse_args(argv)

    from tests.pipeline.ray_cluster import LoopbackCluster  # sets Ray's env, then imports ray

    if args.sleep_items:
        from pipeline.registry import STAGES_PACKAGE_ENV

        os.environ[STAGES_PACKAGE_ENV] = "tests.pipeline.toy_stages"  # the workers' stages too
        import tests.pipeline.toy_stages  # noqa: F401  (registers the toy stages)

        stage, n = "toy_numbers", args.sleep_items
        toy = {"n_items": n, "num_shards": args.shards, "sleep": args.item_s}
        sections = {"toy_numbers": toy}
        what = f"toy_numbers, {n} items sleeping {args.item_s} s each"
    else:
        import stages.decompose.stage  # noqa: F401  (registers the stage)

        stage, n = "decompose", len(args.objects)
        sections = fast({"decompose": {"objects": args.objects, "num_shards": args.shards}})
        what = f"decompose, {n} procedural objects ({', '.join(args.objects)})"
    load0 = os.getloadavg()
    root = Path(tempfile.mkdtemp(prefix="dexforge-executors-"))
    nodes, cpus = args.ray_nodes, 2 // args.ray_nodes
    cluster = LoopbackCluster(root / "cluster", nodes=nodes, cpus=cpus).start()
    try:
        from pipeline.ray_executor import RayExecutor

        configs = {
            "serial": SerialExecutor,
            "pool-1": lambda: LocalExecutor(1),
            "pool-2": lambda: LocalExecutor(2),
            "ray-2": lambda: RayExecutor(None, cluster.address),
        }
        rows = {
            k: _measure(k, make, stage, sections, root, args.repeats) for k, make in configs.items()
        }
    finally:
        leaked = cluster.stop()
    load1 = os.getloadavg()
    same = len({tuple(sorted(r["ids"].items())) for r in rows.values()}) == 1

    print(f"{what}, {args.shards} shards; ray-2: {nodes} node(s) x {cpus} CPU on loopback;")
    print(f"best of {args.repeats}; load average {load0[0]:.1f} before, {load1[0]:.1f} after")
    print(f"{os.cpu_count()} cores")
    head = f"{'executor':<8} {'phase':<5} {'wall s':>7} {'item s':>7} {'items/s':>8}"
    head += f" {'vs pool-2':>9}"
    print(head)
    print("-" * len(head))
    for name, r in rows.items():
        for phase, (wall, item_s) in r["best"].items():
            ref = rows["pool-2"]["best"][phase][0]
            print(
                f"{name:<8} {phase:<5} {wall:7.2f} {item_s:7.2f} {n / wall:8.2f} {wall / ref:8.2f}x"
            )
    print("-" * len(head))
    for phase in ("cold", "warm"):
        ray_w, pool_w = rows["ray-2"]["best"][phase][0], rows["pool-2"]["best"][phase][0]
        print(
            f"ray-2 vs pool-2 {phase}: {100 * (ray_w / pool_w - 1):+.1f} % wall, "
            f"{1000 * (ray_w - pool_w) / n:+.0f} ms per item"
        )
    print(f"artifact ids identical across executors: {'yes' if same else 'NO'}")
    if leaked:
        print(f"processes of the benchmark's cluster left behind (killed): {leaked}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
