"""Benchmark of the decompose stage against plain CoACD (default parameters, raw scan).

Runs the real YCB scans in ../shared/ycb (when present) and the procedural catalog through
``decompose_object`` (cold), then again through a content-keyed cache (warm), and times plain
``coacd.run_coacd`` with its defaults on each raw scan in the same run. Everything is
single-threaded (OMP_NUM_THREADS=1), so the baseline never takes more than one core.

    python -m benchmarks.decompose                        # everything (baseline: minutes/scan)
    python -m benchmarks.decompose --skip-baseline        # ours only
    python -m benchmarks.decompose --objects 025_mug,mug --limit 2

Targets: total time on the real scans <= 1/5 of the baseline's, <= 24 hulls per object,
volume error <= 15 %, cached rerun of the whole set < 2 s.

Columns: "parts" / "p err" are CoACD's own hulls before the least-added-volume merge and their
volume error (where the error comes from). For the thin shells of revolution named by
--shell-bound (bowls) a curvature estimate of the least error ANY max_convex_hull convex pieces
covering the shell can reach is printed (stages/decompose/bounds.py).
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # before coacd loads its OpenMP runtime

import argparse  # noqa: E402
import json  # noqa: E402
import shutil  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from importlib import metadata  # noqa: E402
from pathlib import Path  # noqa: E402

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


def _cached(source: ObjectSource, cfg: DecomposeConfig, cache: Path) -> tuple[dict, bool]:
    """Looks the object up by its content key; decomposes it on a miss."""
    slot = cache / source_key(source, cfg)
    props_path = slot / "props.json"
    if props_path.is_file():
        return json.loads(props_path.read_text()), True
    tmp = Path(tempfile.mkdtemp(dir=cache))
    props = decompose_object(source, cfg, tmp)
    tmp.rename(slot)
    return props, False


def _baseline(source: ObjectSource, cache: Path | None) -> dict:
    """Plain CoACD (its defaults) on the raw scan: wall and CPU seconds, hull count, and its
    hulls' volume. With ``cache`` (a JSON file) a result is kept per scan content and coacd
    version and reused, so a rerun on a loaded machine need not pay minutes per scan again."""
    key = f"{source.sha256}:coacd-{metadata.version('coacd')}"
    known = json.loads(cache.read_text()) if cache and cache.is_file() else {}
    if key in known:
        return {**known[key], "cached": True}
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


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--objects", default="", help="comma-separated ids (YCB or catalog)")
    ap.add_argument("--limit", type=int, default=0, help="at most this many objects per source")
    ap.add_argument("--skip-baseline", action="store_true", help="do not run plain CoACD")
    ap.add_argument("--ycb-root", default=str(DEFAULT_YCB), help="YCB root ('' = none)")
    ap.add_argument("--cache", default="", help="cache dir (default: a fresh temporary dir)")
    ap.add_argument("--json", default="", help="also write the results to this JSON file")
    ap.add_argument(
        "--shell-bound",
        default="024_bowl,bowl",
        help="comma-separated ids of thin shells of revolution to bound ('' = none)",
    )
    args = ap.parse_args(argv)
    wanted = {o for o in args.objects.split(",") if o}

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
        f"{'object':22s} {'src':4s} {'ours s':>7s} {'hulls':>5s} {'vol err':>7s} {'parts':>5s} "
        f"{'p err':>7s} {'check':>5s} {'base s':>7s} {'b hulls':>7s} {'b err':>7s} {'speedup':>7s}"
    )
    print(header)
    print("-" * len(header))
    for cfg, src in sources:
        t = time.perf_counter()
        try:
            props, _ = _cached(src, cfg, cache)
        except MeshError as exc:
            print(f"{src.object_id:22s} FAILED: {exc}")
            rows.append({"object": src.object_id, "kind": src.kind, "error": str(exc)})
            continue
        ours = time.perf_counter() - t  # decompose (or cache lookup) wall time
        row = {
            "object": src.object_id,
            "kind": src.kind,
            "seconds": ours,
            "hulls": props["hull_count"],
            "volume": props["volume"],
            "volume_error": props["volume_error"],
            "parts": props["coacd_parts"],
            "parts_volume_error": props["coacd_parts_volume_error"],
            "self_check": props["self_check"]["ok"],
        }
        if src.kind == "ycb" and not args.skip_baseline:
            row["baseline"] = _baseline(src, props["volume"])
        b = row.get("baseline")
        print(
            f"{src.object_id:22s} {src.kind[:4]:4s} {ours:7.2f} {row['hulls']:5d} "
            f"{row['volume_error']:7.1%} {row['parts']:5d} {row['parts_volume_error']:7.1%} "
            f"{'ok' if row['self_check'] else 'FAIL':>5s} "
            + (
                f"{b['seconds']:7.1f} {b['hulls']:7d} {b['volume_error']:7.1%} "
                f"{b['seconds'] / ours:6.1f}x"
                if b
                else f"{'-':>7s} {'-':>7s} {'-':>7s} {'-':>7s}"
            ),
            flush=True,
        )
        rows.append(row)

    t = time.perf_counter()
    hits = sum(_cached(src, cfg, cache)[1] for cfg, src in sources)
    cached_s = time.perf_counter() - t
    ok = [r for r in rows if "error" not in r]
    ycb = [r for r in ok if r["kind"] == "ycb"]
    print("-" * len(header))
    for kind, group in (("ycb", ycb), ("procedural", [r for r in ok if r["kind"] != "ycb"])):
        if group:
            print(
                f"{kind}: {len(group)} objects, {sum(r['seconds'] for r in group):.1f} s, "
                f"max hulls {max(r['hulls'] for r in group)}, max vol err "
                f"{max(r['volume_error'] for r in group):.1%}, within 15 %: "
                f"{sum(r['volume_error'] <= 0.15 for r in group)}/{len(group)}, self-check "
                f"{sum(r['self_check'] for r in group)}/{len(group)}"
            )
    based = [r for r in ycb if "baseline" in r]
    if based:
        ours_s = sum(r["seconds"] for r in based)
        base_s = sum(r["baseline"]["seconds"] for r in based)
        print(
            f"baseline (plain CoACD defaults, raw scans, same run): {base_s:.1f} s vs ours "
            f"{ours_s:.1f} s on the same {len(based)} scans -> ratio ours/baseline "
            f"{ours_s / base_s:.3f} (target <= 0.2)"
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
