"""Benchmark: the contacts stage's CPU per sample, this tree against a baseline source tree.

Runs the same chunks (procedural objects x modes, one chunk of ``--samples`` samples each) with
both trees' code, in two child processes side by side (one per tree, so that both see the same
load on a shared machine; ``python -c`` with the tree first on ``sys.path``; only
``stages.contacts.chunk.run_chunk`` and the contacts config are used, which both trees have).
A chunk's CPU time (``time.process_time`` around ``run_chunk``; the object's scene is built
before the timing) is per sample; the rows of both trees are compared (the cut is meant to
change no result). The table ends with the full profile's projection (params.yaml's sample
counts per object, for 88 objects and for the full profile's 176, which hold the 1.25x scaled
copies).

    git archive main | tar -x -C /tmp/main_src      # a baseline tree (or a git worktree)
    python -m benchmarks.contacts_ab --baseline /tmp/main_src [--samples 32] [--objects ...]
        [--modes push grasp hold] [--decompose data/decompose] [--set grasp_tries=8 ...]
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
with open(sys.argv[1], "rb") as f:
    chunks, n, extra = pickle.load(f)
cfg = ContactsConfig(push_samples=n, grasp_samples=n, hold_samples=n, **extra)
out = []
for name, xml, mode in chunks:
    object_context(cfg, xml)
    t = time.process_time()
    res = run_chunk(cfg, WorkItem(name, xml, mode, 0, n, 0))
    out.append((time.process_time() - t, res.rows, res.rejected))
with open(sys.argv[2], "wb") as f:
    pickle.dump(out, f)
"""


def _start(tree: Path, job: Path, out: Path) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(tree), OMP_NUM_THREADS="1")
    return subprocess.Popen([sys.executable, "-c", CHILD, str(job), str(out)], cwd=tree, env=env)


def _settings(pairs: list[str]) -> dict:
    """``KEY=VALUE`` contacts settings (values read as YAML) for this tree's runs."""
    out = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise SystemExit(f"--set {pair!r}: expected KEY=VALUE (a contacts setting)")
        out[key] = yaml.safe_load(value)
    return out


def _objects(names: list[str], tmp: Path, artifact: Path | None) -> dict[str, str]:
    """The objects of a decompose artifact (``artifact``, or this tree's decompose of the
    procedural objects in ``tmp``): the same input for both trees."""
    from pipeline.runner import RunSpec, run_stage
    from stages.decompose import stage as _decompose  # noqa: F401  (registers it)
    from stages.decompose.reader import object_dirs

    if artifact is None:
        run_stage(RunSpec("decompose", {"decompose": {"objects": names}}, tmp, ROOT))
        artifact = tmp / "decompose"
    dirs = object_dirs(sorted(artifact.glob("shard-*")))
    missing = sorted(set(names) - set(dirs))
    if missing:
        raise SystemExit(f"decompose artifact {str(artifact)!r} lacks objects {missing}")
    return {k: str(dirs[k] / "object.xml") for k in sorted(dirs) if k in names}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", type=Path, required=True, help="baseline source tree")
    parser.add_argument("--samples", type=int, default=32, help="samples per object and mode")
    parser.add_argument("--objects", nargs="*", default=OBJECTS)
    parser.add_argument("--modes", nargs="*", default=["push", "grasp", "hold"])
    parser.add_argument(
        "--decompose", type=Path, help="an existing decompose artifact (default: decompose here)"
    )
    parser.add_argument(
        "--set",
        nargs="*",
        default=[],
        metavar="KEY=VALUE",
        help="contacts settings of this tree's runs only (e.g. grasp_tries=8)",
    )
    args = parser.parse_args()
    base = args.baseline.resolve()
    if not (base / "stages" / "contacts" / "chunk.py").is_file():
        parser.error(f"--baseline {str(base)!r} is no dexforge source tree (no stages/contacts)")
    if args.samples < 1:
        parser.error("--samples must be >= 1")
    n = args.samples
    cpu = {tree: Counter() for tree in ("base", "new")}
    count, accepted, identical = Counter(), Counter(), True
    rows = {tree: {} for tree in ("base", "new")}  # mode -> that tree's accepted rows
    print("object       mode   base CPU-s/sample  this CPU-s/sample  speed-up  accepted  same rows")
    with tempfile.TemporaryDirectory() as tmp:
        xmls = _objects(list(args.objects), Path(tmp), args.decompose)
        chunks = [(name, xml, mode) for name, xml in xmls.items() for mode in args.modes]
        jobs = {tree: Path(tmp) / f"{tree}-job.pkl" for tree in ("base", "new")}
        for tree, extra in (("base", {}), ("new", _settings(args.set))):
            with open(jobs[tree], "wb") as f:
                pickle.dump((chunks, n, extra), f)
        outs = {tree: Path(tmp) / f"{tree}.pkl" for tree in ("base", "new")}
        procs = [_start(t, jobs[k], outs[k]) for k, t in (("base", base), ("new", ROOT))]
        if any(p.wait() != 0 for p in procs):
            raise SystemExit("a child run failed (its traceback is above)")
        results = {}
        for tree, path in outs.items():
            with open(path, "rb") as f:
                results[tree] = pickle.load(f)
    for (name, _, mode), (tb, rows_b, rej_b), (tn, rows_n, rej_n) in zip(
        chunks, results["base"], results["new"], strict=True
    ):
        same = rej_b == rej_n and all(np.array_equal(rows_b[k], rows_n[k]) for k in rows_b)
        identical &= same
        cpu["base"][mode] += tb
        cpu["new"][mode] += tn
        count[mode] += n
        accepted[mode] += len(rows_n["config_id"])
        for tree, r in (("base", rows_b), ("new", rows_n)):
            rows[tree].setdefault(mode, []).append(r)
        print(
            f"{name:12s} {mode:5s}  {tb / n:17.4f}  {tn / n:17.4f}  {tb / tn:7.2f}x  "
            f"{len(rows_n['config_id']):4d}/{n:<4d} {'yes' if same else 'NO':>9s}"
        )
    _projection(cpu, count, accepted, identical)
    _quality(cpu, rows)
    return 0


def _quality(cpu, rows) -> None:
    """Per mode and tree: accepted rows, CPU-s per accepted row and the rows' quality
    measures (means over accepted rows): max_depth [mm] (deepest non-pad penetration),
    closure_quality, contacting fingers, |surface_distance| of the contacting pads [mm],
    IK residual [mm] and iterations."""
    print(
        "\nmode   tree  accepted  CPU-s/accepted  max_depth_mm  closure_q  fingers  "
        "|pad dist|_mm  residual_mm  iterations"
    )
    for mode in rows["base"]:
        for tree in ("base", "new"):
            parts = rows[tree][mode]
            col = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
            a = len(col["config_id"])
            if a == 0:
                print(f"{mode:5s}  {tree:4s}  {a:8d}")
                continue
            contact = col["in_contact"]
            pad = np.abs(col["surface_distance"])[contact].mean() * 1e3
            closure = np.nanmean(col["closure_quality"])
            print(
                f"{mode:5s}  {tree:4s}  {a:8d}  {cpu[tree][mode] / a:14.4f}  "
                f"{col['max_depth'].mean() * 1e3:12.3f}  {closure:9.4f}  "
                f"{contact.sum(axis=1).mean():7.2f}  {pad:13.3f}  "
                f"{col['residual'].mean() * 1e3:11.3f}  {col['iterations'].mean():10.1f}"
            )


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
