"""Benchmark of the decompose stage against plain CoACD (default parameters, raw scan).

Runs the real YCB scans in ../shared/ycb (when present) and the procedural catalog through
``decompose_object`` (cold), then again through a content-keyed cache (warm), and times plain
``coacd.run_coacd`` with its defaults on each raw scan in the same run (``--baseline-cache``
keeps its results per scan content and coacd version for later runs: minutes per scan).
Everything is single-threaded (OMP_NUM_THREADS=1); times are CPU seconds of this process
(``time.process_time``), which a loaded machine inflates far less than wall time.

    python -m benchmarks.decompose                        # everything
    python -m benchmarks.decompose --skip-baseline --skip-steps
    python -m benchmarks.decompose --objects 024_bowl,025_mug,002_master_chef_can

Columns: collision fidelity p50/p95/max [mm] (stages/decompose/fidelity.py: the worse of
collision -> scan and scan -> collision), hulls, adaptive rounds, CPU-s, plain CoACD CPU-s and
the ratio ours/plain, and the MuJoCo step-rate ratio of the hand + the object with these hulls
vs the fixed 24-hull pipeline's (today's) hulls of the same object (a settle-and-grasp
rollout, best of interleaved repeats). Targets: p95 <= 2 mm and max <= 6 mm on every scan,
ratio <= 0.2 per scan, cached rerun < 2 s, step-rate ratio >= 0.8.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # before coacd loads its OpenMP runtime

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import shutil  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from importlib import metadata  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from stages.decompose import (  # noqa: E402
    DecomposeConfig,
    MeshError,
    ObjectSource,
    decompose_object,
    list_sources,
    source_key,
)
from stages.decompose.bounds import shell_excess_bound  # noqa: E402
from stages.decompose.convex import hull_union_volume, run_coacd_default  # noqa: E402
from stages.decompose.core import load_object_mesh  # noqa: E402
from stages.decompose.mesh import load_mesh  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
#: the real scans beside the checkout (../shared/ycb; from a worktree in wt/, ../../shared/ycb)
DEFAULT_YCB = next(
    (p for p in (REPO.parent / "shared" / "ycb", REPO.parents[1] / "shared" / "ycb") if p.is_dir()),
    REPO.parent / "shared" / "ycb",
)


def _cached(source: ObjectSource, cfg: DecomposeConfig, cache: Path) -> tuple[dict, bool, Path]:
    """Looks the object up by its content key; decomposes it on a miss (its CPU seconds are
    kept beside it in bench.json, so a rerun on the cache reports the cold run's)."""
    slot = cache / source_key(source, cfg)
    props_path = slot / "props.json"
    if props_path.is_file():
        return json.loads(props_path.read_text()), True, slot
    tmp = Path(tempfile.mkdtemp(dir=cache))
    c = time.process_time()
    props = decompose_object(source, cfg, tmp)
    (tmp / "bench.json").write_text(json.dumps({"cpu_seconds": time.process_time() - c}))
    tmp.rename(slot)
    return props, False, slot


def fixed(cfg: DecomposeConfig) -> DecomposeConfig:
    """The same config without room to adapt: today's fixed 24-hull pipeline."""
    return dataclasses.replace(cfg, hull_cap=cfg.max_convex_hull, min_threshold=cfg.threshold)


def _baseline(source: ObjectSource, cache: Path | None, run: bool = True) -> dict | None:
    """Plain CoACD (its defaults) on the raw scan: wall and CPU seconds, hull count, and its
    hulls' volume. With ``cache`` (a JSON file) a result is kept per scan content and coacd
    version and reused, so a rerun on a loaded machine need not pay minutes per scan again."""
    key = f"{source.sha256}:coacd-{metadata.version('coacd')}"
    known = json.loads(cache.read_text()) if cache and cache.is_file() else {}
    if key in known:
        return {**known[key], "cached": True}
    if not run:
        return None
    mesh = load_mesh(source.path_or_spec)
    t, c = time.perf_counter(), time.process_time()
    hulls = run_coacd_default(mesh)
    out = {
        "seconds": time.perf_counter() - t,
        "cpu_seconds": time.process_time() - c,
        "hulls": len(hulls),
        "hull_volume": hull_union_volume(hulls),
        "object": source.object_id,
    }
    if cache:
        known = json.loads(cache.read_text()) if cache.is_file() else {}
        known[key] = out
        cache.write_text(json.dumps(known, indent=2, sort_keys=True))
    return {**out, "cached": False}


def _shell_bounds(
    sources: list[tuple[DecomposeConfig, ObjectSource]], rows: list[dict], wanted: set[str]
) -> list[dict]:
    """Prints the curvature estimate of the least volume error for the named shells."""
    errors = {r["object"]: r["volume_error"] for r in rows if "error" not in r}
    volumes = {r["object"]: r["volume"] for r in rows if "error" not in r}
    out = []
    for cfg, src in sources:
        if src.object_id not in wanted or src.object_id not in errors:
            continue
        mesh, volume = load_object_mesh(src, cfg), volumes[src.object_id]
        bound = shell_excess_bound(mesh, cfg.max_convex_hull)
        out.append(
            {
                "object": src.object_id,
                "hulls": cfg.max_convex_hull,
                "least_volume_error": bound.excess / volume,
                "hulls_for_15pct": bound.hulls_for(0.15 * volume),
                "volume_error": errors[src.object_id],
            }
        )
        print(
            f"shell bound {src.object_id}: any {cfg.max_convex_hull} convex pieces covering it "
            f"add >= ~{bound.excess / volume:.0%} of its filled volume {volume * 1e6:.1f} cm^3 "
            f"(ours {errors[src.object_id]:.1%}); <= 15 % needs >= ~"
            f"{bound.hulls_for(0.15 * volume)} pieces"
        )
    return out


def grasp_rate(object_dirs: list[Path], steps: int = 600, repeats: int = 3) -> list[dict]:
    """mj_step rate of dexforge's hand + each object in a settle-and-grasp rollout.

    The scene of stages/sim/scene.py; 100 steps settling with the hand open, then the wrist
    lowers 10 cm while the fingers close to 80 % of their range. Repeats are interleaved over
    the objects and the best of each is kept, so load from other processes hits all alike.
    Returns per object: steps/s (CPU), object contacts per step.
    """
    import mujoco

    from stages.sim.hand_spec import load_hand_spec
    from stages.sim.scene import build_scene

    spec = load_hand_spec("dexforge_right")
    runs = []
    for d in object_dirs:
        scene = build_scene(spec, d / "object.xml")
        m = scene.model
        data = mujoco.MjData(m)
        scene.reset(data)
        a_open = scene.pose_ctrl(data, spec.pose_vector("open"))
        jnt = m.dof_jntid[scene.finger_dof_adr]
        lo, hi = m.jnt_range[jnt].T
        a_closed = scene.pose_ctrl(data, lo + 0.8 * (hi - lo), np.array([0, 0, -0.1, 0, 0, 0]))
        w = np.clip((np.arange(steps) - 100) / (steps - 100), 0, 1)[:, None]
        runs.append((scene, data, (1 - w) * a_open + w * a_closed))
    best = [np.inf] * len(runs)
    contacts = [0] * len(runs)
    for _ in range(repeats):
        for k, (scene, data, ctrl) in enumerate(runs):
            scene.reset(data)
            body = scene.model.geom_bodyid
            n = 0
            t = time.process_time()
            for a in ctrl:
                scene.set_action(data, a)
                mujoco.mj_step(scene.model, data)
                c = data.contact
                n += int(
                    np.sum(
                        (body[c.geom1] == scene.object_body_id)
                        | (body[c.geom2] == scene.object_body_id)
                    )
                )
            best[k] = min(best[k], time.process_time() - t)
            contacts[k] = n / len(ctrl)
    pairs = zip(best, contacts, strict=True)
    return [{"steps_per_s": steps / b, "object_contacts": c} for b, c in pairs]


def _row(src, props, cpu, base, step) -> dict:
    fid = props["fidelity"]
    row = {
        "object": src.object_id,
        "kind": src.kind,
        "cpu_seconds": cpu,
        "hulls": props["hull_count"],
        "rounds": fid["rounds"],
        "threshold": fid["threshold"],
        "p50": fid["p50_mm"],
        "p95": fid["p95_mm"],
        "max": fid["max_mm"],
        "within": fid["within"],
        "fidelity": fid,
        "volume_error": props["volume_error"],
        "volume": props["volume"],
        "self_check": props["self_check"]["ok"],
    }
    if base:
        row["baseline"] = base
        row["ratio"] = cpu / base["cpu_seconds"]
    if step:
        row["step"] = step
    return row


def _line(r: dict) -> str:
    b, st = r.get("baseline"), r.get("step")
    return (
        f"{r['object']:22s} {r['kind'][:4]:4s} {r['p50']:6.2f} {r['p95']:6.2f} {r['max']:6.2f} "
        f"{r['hulls']:5d} {r['rounds']:3d} {r['cpu_seconds']:7.1f} "
        + (f"{b['cpu_seconds']:7.1f} {r['ratio']:6.3f} " if b else f"{'-':>7s} {'-':>6s} ")
        + (f"{st['ratio']:6.2f} ({st['today_hulls']:2d} h)" if st else f"{'-':>6s}")
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--objects", default="", help="comma-separated ids (YCB or catalog)")
    ap.add_argument("--limit", type=int, default=0, help="at most this many objects per source")
    ap.add_argument(
        "--skip-baseline", action="store_true", help="do not run plain CoACD (cached runs shown)"
    )
    ap.add_argument("--skip-steps", action="store_true", help="no step-rate comparison")
    ap.add_argument("--ycb-root", default=str(DEFAULT_YCB), help="YCB root ('' = none)")
    ap.add_argument("--cache", default="", help="cache dir (default: a fresh temporary dir)")
    ap.add_argument("--baseline-cache", default="", help="JSON file keeping plain CoACD runs")
    ap.add_argument("--json", default="", help="also write the results to this JSON file")
    ap.add_argument(
        "--shell-bound",
        default="",
        help="comma-separated ids of thin shells of revolution to bound the volume error of",
    )
    args = ap.parse_args(argv)
    wanted = {o for o in args.objects.split(",") if o}
    base_cache = Path(args.baseline_cache) if args.baseline_cache else None

    configs = [DecomposeConfig()]
    if args.ycb_root and Path(args.ycb_root).is_dir():
        configs.insert(0, DecomposeConfig(source="ycb", ycb_root=args.ycb_root))
    else:
        print(f"# no YCB root at {args.ycb_root!r}: procedural set only", file=sys.stderr)
    sources: list[tuple[DecomposeConfig, ObjectSource]] = []
    for cfg in configs:
        chosen = [s for s in list_sources(cfg, REPO) if not wanted or s.object_id in wanted]
        sources += [(cfg, s) for s in chosen[: args.limit or None]]
    cache = Path(args.cache) if args.cache else Path(tempfile.mkdtemp(prefix="decomp-bench-"))
    cache.mkdir(parents=True, exist_ok=True)

    rows = []
    header = (
        f"{'object':22s} {'src':4s} {'p50':>6s} {'p95':>6s} {'max':>6s} {'hulls':>5s} "
        f"{'rnd':>3s} {'cpu s':>7s} {'base s':>7s} {'ratio':>6s} {'steps':>6s}"
    )
    print(header + "   (fidelity mm; steps: step rate vs today's hulls)")
    print("-" * len(header))
    for cfg, src in sources:
        c = time.process_time()
        try:
            props, hit, slot = _cached(src, cfg, cache)
        except MeshError as exc:
            print(f"{src.object_id:22s} FAILED: {exc}")
            rows.append({"object": src.object_id, "kind": src.kind, "error": str(exc)})
            continue
        cpu = time.process_time() - c  # decompose CPU time
        if hit and (slot / "bench.json").is_file():  # the cold run's
            cpu = json.loads((slot / "bench.json").read_text())["cpu_seconds"]
        base = None
        if src.kind == "ycb" and (base_cache or not args.skip_baseline):
            base = _baseline(src, base_cache, run=not args.skip_baseline)
        step = None
        if not args.skip_steps and props["fidelity"]["rounds"] > 0:
            today, _, today_slot = _cached(src, fixed(cfg), cache)
            new_rate, old_rate = grasp_rate([slot, today_slot])
            step = {
                "ratio": new_rate["steps_per_s"] / old_rate["steps_per_s"],
                "new": new_rate,
                "today": old_rate,
                "today_hulls": today["hull_count"],
                "today_fidelity": today["fidelity"],
            }
        rows.append(_row(src, props, cpu, base, step))
        print(_line(rows[-1]), flush=True)

    t = time.perf_counter()
    hits = sum(_cached(src, cfg, cache)[1] for cfg, src in sources)
    cached_s = time.perf_counter() - t
    ok = [r for r in rows if "error" not in r]
    print("-" * len(header))
    for kind in ("ycb", "procedural"):
        group = [r for r in ok if r["kind"] == kind]
        if not group:
            continue
        p95s = [r["p95"] for r in group]
        hulls = [r["hulls"] for r in group]
        print(
            f"{kind}: {len(group)} objects, {sum(r['cpu_seconds'] for r in group):.1f} CPU-s, "
            f"median p95 {statistics.median(p95s):.2f} mm, worst p95 {max(p95s):.2f} mm, worst "
            f"max {max(r['max'] for r in group):.2f} mm, within bound "
            f"{sum(r['within'] for r in group)}/{len(group)}, hulls {min(hulls)}-{max(hulls)}, "
            f"self-check {sum(r['self_check'] for r in group)}"
            f"/{len(group)}"
        )
    based = [r for r in ok if "baseline" in r]
    if based:
        ours_s = sum(r["cpu_seconds"] for r in based)
        base_s = sum(r["baseline"]["cpu_seconds"] for r in based)
        print(
            f"plain CoACD (defaults, raw scans): {base_s:.1f} CPU-s vs ours {ours_s:.1f} on the "
            f"same {len(based)} scans -> total ratio {ours_s / base_s:.3f}, worst per scan "
            f"{max(r['ratio'] for r in based):.3f} (target <= 0.2 per scan)"
        )
    stepped = [r for r in ok if "step" in r]
    if stepped:
        worst = min(r["step"]["ratio"] for r in stepped)
        print(
            f"step rate vs today's hulls (settle-and-grasp): worst {worst:.2f}x over "
            f"{len(stepped)} refined objects (target >= 0.8)"
        )
    print(
        f"cached rerun of all {len(sources)} objects: {cached_s:.3f} s, {hits} cache hits "
        "(target < 2 s)"
    )
    bounds = _shell_bounds(sources, rows, {o for o in args.shell_bound.split(",") if o})
    if args.json:
        Path(args.json).write_text(
            json.dumps({"rows": rows, "cached_seconds": cached_s, "shell_bounds": bounds}, indent=2)
        )
    if not args.cache:
        shutil.rmtree(cache, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
