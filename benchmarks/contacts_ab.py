"""Benchmark: the contacts stage's CPU per sample, this tree against a baseline source tree.

Runs the same chunks (procedural objects x modes, one chunk of ``--samples`` samples each) with
both trees' code, alternating baseline / this tree per chunk so that both see the same load,
each in a child process of its own (``python -c`` with the tree first on ``sys.path``; only
``stages.contacts.chunk.run_chunk`` and the contacts config are used, which both trees have).
A chunk's CPU time (``time.process_time`` around ``run_chunk``; the object's scene is built
before the timing) is per sample; the rows of both trees are compared (the cut is meant to
change no result). The table ends with the full profile's projection (params.yaml's sample
counts per object, for 88 objects and for the full profile's 176, which hold the 1.25x scaled
copies).

    git archive main | tar -x -C /tmp/main_src      # a baseline tree (or a git worktree)
    python -m benchmarks.contacts_ab --baseline /tmp/main_src [--samples 32] [--objects ...]
"""

from __future__ import annotations

import argparse
import os
import pickle
import subprocess
import sys
import tempfile
from collections import Counter
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
FULL_OBJECTS = (88, 176)  # YCB objects; with the default decompose.scales [1.25]
OBJECTS = ["ball", "book", "bowl", "box", "brick", "can_large", "can_small", "mug", "stick"]
CHILD = """
import os, pickle, sys, time
for v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[v] = "1"
from stages.contacts.chunk import WorkItem, object_context, run_chunk
from stages.contacts.config import ContactsConfig
name, xml, mode, n, out = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4]), sys.argv[5]
cfg = ContactsConfig(push_samples=n, grasp_samples=n, hold_samples=n)
object_context(cfg, xml)
t = time.process_time()
res = run_chunk(cfg, WorkItem(name, xml, mode, 0, n, 0))
dt = time.process_time() - t
with open(out, "wb") as f:
    pickle.dump((dt, res.rows, res.rejected), f)
"""


def _run(tree: Path, args: list[str], out: Path):
    env = dict(os.environ, PYTHONPATH=str(tree), OMP_NUM_THREADS="1")
    subprocess.run([sys.executable, "-c", CHILD, *args, str(out)], cwd=tree, env=env, check=True)
    with open(out, "rb") as f:
        return pickle.load(f)


def _objects(names: list[str], tmp: Path) -> dict[str, str]:
    """This tree's decompose artifact of the procedural objects (the same input for both)."""
    from pipeline.runner import RunSpec, run_stage
    from stages.decompose import stage as _decompose  # noqa: F401  (registers it)
    from stages.decompose.reader import object_dirs

    run_stage(RunSpec("decompose", {"decompose": {"objects": names}}, tmp, ROOT))
    dirs = object_dirs(sorted((tmp / "decompose").glob("shard-*")))
    return {k: str(dirs[k] / "object.xml") for k in sorted(dirs) if k in names}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", type=Path, required=True, help="baseline source tree")
    parser.add_argument("--samples", type=int, default=32, help="samples per object and mode")
    parser.add_argument("--objects", nargs="*", default=OBJECTS)
    parser.add_argument("--modes", nargs="*", default=["push", "grasp", "hold"])
    args = parser.parse_args()
    base = args.baseline.resolve()
    if not (base / "stages" / "contacts" / "chunk.py").is_file():
        parser.error(f"--baseline {str(base)!r} is no dexforge source tree (no stages/contacts)")
    if args.samples < 1:
        parser.error("--samples must be >= 1")
    n = args.samples
    cpu = {tree: Counter() for tree in ("base", "new")}
    count, accepted, identical = Counter(), Counter(), True
    print("object       mode   base CPU-s/sample  this CPU-s/sample  speed-up  accepted  same rows")
    with tempfile.TemporaryDirectory() as tmp:
        xmls = _objects(list(args.objects), Path(tmp))
        out = Path(tmp) / "chunk.pkl"
        for name, xml in xmls.items():
            for mode in args.modes:
                argv = [name, xml, mode, str(n)]
                tb, rows_b, rej_b = _run(base, argv, out)
                tn, rows_n, rej_n = _run(ROOT, argv, out)
                same = rej_b == rej_n and all(np.array_equal(rows_b[k], rows_n[k]) for k in rows_b)
                identical &= same
                cpu["base"][mode] += tb
                cpu["new"][mode] += tn
                count[mode] += n
                accepted[mode] += len(rows_n["config_id"])
                print(
                    f"{name:12s} {mode:5s}  {tb / n:17.4f}  {tn / n:17.4f}  {tb / tn:7.2f}x  "
                    f"{len(rows_n['config_id']):4d}/{n:<4d} {'yes' if same else 'NO':>9s}",
                    flush=True,
                )
    _projection(cpu, count, accepted, identical)
    return 0


def _projection(cpu, count, accepted, identical) -> None:
    full = yaml.safe_load((ROOT / "params.yaml").read_text())["profiles"]["full"]["contacts"]
    print(
        "\nmode   accepted  base CPU-s/sample  this CPU-s/sample  speed-up  "
        + "  ".join(f"full CPU-h ({k} obj) base -> this" for k in FULL_OBJECTS)
    )
    hours = {tree: Counter() for tree in cpu}
    for mode in count:
        per = {tree: cpu[tree][mode] / count[mode] for tree in cpu}
        samples = full.get(f"{mode}_samples", 0)
        cols = []
        for k in FULL_OBJECTS:
            for tree in cpu:
                hours[tree][k] += k * samples * per[tree] / 3600
            base_h, new_h = (k * samples * per[tree] / 3600 for tree in ("base", "new"))
            cols.append(f"{base_h:13.2f} -> {new_h:5.2f}")
        print(
            f"{mode:5s}  {accepted[mode]:4d}/{count[mode]:<4d}  {per['base']:17.4f}  "
            f"{per['new']:17.4f}  {per['base'] / per['new']:7.2f}x  " + "  ".join(cols)
        )
    print(
        "full profile contacts: "
        + "; ".join(
            f"{k} objects {hours['base'][k]:.1f} -> {hours['new'][k]:.1f} CPU-h"
            for k in FULL_OBJECTS
        )
        + f"; rows {'identical' if identical else 'DIFFERENT'}"
    )


if __name__ == "__main__":
    sys.exit(main())
