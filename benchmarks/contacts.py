"""Benchmark of the contacts-stage IK: batched solver vs the per-configuration mink loop.

Both solvers get identical problems: the real dexforge_right hand in the tabletop scene (6-DoF
wrist + finger joints optimised, every pad site a position target, posture regulariser), targets
from forward kinematics of random feasible configurations, and the same start pose (the hand
spec's neutral pose, wrist at zero). Everything runs on one thread; the table reports
configurations per second per core, fingertip (pad) errors, iterations and the throughput ratio.
Then the whole stage per object and mode: acceptance, an independent tolerance check, the share
of accepted configurations in force closure (``closure_quality`` > 0) and CPU time, of the
stage's path and of the reference path in the same run (the grasp sampler's eager draws and
the full ``mj_fwdPosition`` collision queries; the rows must be identical); then per mode the
acceptance, mean Ferrari-Canny epsilon, CPU-s per sample and the full profile's projected
CPU-hours of both paths.

Run from the repository root:  python -m benchmarks.contacts [--batch 512] [--mink 50] [--seed 0]
    [--stage-samples 32] [--objects ball mug ...] [--no-reference]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import importlib.util  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections import Counter  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from stages.ik import IKProblem, IKResult, forward_points, solve_batched, solve_mink  # noqa: E402

HAND = "dexforge_right"
TOL = 1e-3  # [m]
FULL_OBJECTS = 88  # the full profile's YCB objects (params.yaml, profiles.full)
WRIST_SLIDE_WEIGHT = 3e-3  # [1/m]
WRIST_HINGE_WEIGHT = 1e-3  # [1/rad]
FINGER_WEIGHT = 3e-4  # [1/rad]


def _real_hand_problem() -> tuple[IKProblem, str] | None:
    """The IK problem on the real hand's tabletop scene, or None when it is not there yet."""
    root = Path(__file__).resolve().parents[1]
    if not (root / "assets" / "hands" / HAND).is_dir():
        return None
    if importlib.util.find_spec("stages.sim.scene") is None:
        return None
    from stages.sim.hand_spec import MOUNT_WRIST_JOINTS, load_hand_spec
    from stages.sim.scene import build_scene

    spec = load_hand_spec(HAND)
    scene = build_scene(spec, None, goal=False)
    model = scene.model
    joints = [*(spec.wrist_joints or MOUNT_WRIST_JOINTS), *spec.finger_joints]
    weights = np.array(
        [WRIST_SLIDE_WEIGHT] * 3
        + [WRIST_HINGE_WEIGHT] * 3
        + [FINGER_WEIGHT] * len(spec.finger_joints)
    )
    reference = np.concatenate([np.zeros(6), spec.pose_vector("neutral")])
    problem = IKProblem.from_names(
        model,
        joints,
        [f.pad_site for f in spec.fingers],
        posture_weights=weights,
        posture_reference=reference,
    )
    label = f"{HAND} tabletop scene: {problem.n_dof} dof, {problem.n_targets} pad targets"
    return problem, label


def _random_q(problem: IKProblem, rng: np.random.Generator, batch: int) -> np.ndarray:
    """Feasible configurations: fingers anywhere in range, wrist within 5 cm / 0.5 rad."""
    lower, upper = problem.lower.copy(), problem.upper.copy()
    lower[:3], upper[:3] = -0.05, 0.05
    lower[3:6], upper[3:6] = -0.5, 0.5
    return rng.uniform(lower, upper, size=(batch, problem.n_dof))


def _timed(run, repeat: int) -> tuple[IKResult, float]:
    """Result and fastest CPU time [s] of this single-threaded process over ``repeat`` runs.

    CPU time rather than wall time: it is the per-core cost and ignores other processes.
    """
    best = np.inf
    for _ in range(repeat):
        start = time.process_time()
        result = run()
        best = min(best, time.process_time() - start)
    return result, best


def _stats(name: str, result: IKResult, seconds: float, count: int) -> list[str]:
    err = result.tip_error * 1e3
    return [
        name,
        f"{count}",
        f"{count / seconds:.1f}",
        f"{np.median(err):.3f}",
        f"{np.percentile(err, 95):.3f}",
        f"{np.median(err.max(axis=1)):.3f}",
        f"{100 * np.mean(result.converged):.1f}",
        f"{np.median(result.iterations):.0f}",
    ]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=512, help="configurations for the batch")
    parser.add_argument("--mink", type=int, default=50, help="configurations for the mink loop")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-iters", type=int, default=50, help="iteration cap of both solvers")
    parser.add_argument("--repeat", type=int, default=3, help="timed runs; the fastest counts")
    parser.add_argument(
        "--stage-samples",
        type=int,
        default=32,
        help="contacts-stage samples per object and mode (0 skips the stage benchmark)",
    )
    parser.add_argument(
        "--objects",
        nargs="*",
        default=["ball", "book", "bowl", "box", "brick", "can_large", "can_small", "mug", "stick"],
        help="procedural objects of the stage benchmark",
    )
    parser.add_argument(
        "--no-reference",
        dest="reference",
        action="store_false",
        help="skip the reference path of the stage benchmark (eager grasp sampling)",
    )
    args = parser.parse_args()
    if args.mink > args.batch or args.mink < 1:
        parser.error("--mink must be in 1..--batch")
    if args.max_iters < 1 or args.repeat < 1:
        parser.error("--max-iters and --repeat must be >= 1")
    found = _real_hand_problem()
    if found is None:
        print(f"contacts benchmark skipped: hand {HAND!r} or stages.sim.scene not present")
        return 0
    problem, label = found
    rng = np.random.default_rng(args.seed)
    targets = forward_points(problem, _random_q(problem, rng, args.batch))
    q0 = np.tile(problem.clip(problem.posture_reference), (args.batch, 1))

    # warm-up: both solvers build their per-problem caches (kinematic plan, mink objects)
    solve_batched(problem, q0[:2], targets[:2], max_iters=2, tol=TOL)
    solve_mink(problem, q0[0], targets[0], max_iters=2, tol=TOL)

    def run_batched() -> IKResult:
        return solve_batched(problem, q0, targets, max_iters=args.max_iters, tol=TOL)

    def run_mink() -> IKResult:
        results = [
            solve_mink(problem, q0[b], targets[b], max_iters=args.max_iters, tol=TOL)
            for b in range(args.mink)
        ]
        return IKResult(*(np.stack(field) for field in zip(*results, strict=True)))

    batched, batched_s = _timed(run_batched, args.repeat)
    mink, mink_s = _timed(run_mink, args.repeat)
    qp_rate = mink.iterations.sum() / mink_s

    subset = IKResult(*(field[: args.mink] for field in batched))
    rows = [
        [
            "solver",
            "configs",
            "configs/s/core",
            "tip err med [mm]",
            "tip err p95 [mm]",
            "worst tip med [mm]",
            "converged %",
            "iters med",
        ],
        _stats("batched (all)", batched, batched_s, args.batch),
        _stats("batched (mink subset)", subset, batched_s * args.mink / args.batch, args.mink),
        _stats("mink loop (daqp)", mink, mink_s, args.mink),
    ]
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    print(label)
    print(
        f"tolerance {TOL * 1e3:.1f} mm, iteration cap {args.max_iters}, one thread, CPU time "
        f"(best of {args.repeat}), seed {args.seed}"
    )
    for i, row in enumerate(rows):
        print("  ".join(c.rjust(w) for c, w in zip(row, widths, strict=True)))
        if i == 0:
            print("  ".join("-" * w for w in widths))
    both = batched.converged[: args.mink] & mink.converged
    print(f"mink QP solves/s: {qp_rate:.0f}; both converged on {both.sum()}/{args.mink}")
    ratio = (args.batch / batched_s) / (args.mink / mink_s)
    print(f"throughput ratio batched / mink: {ratio:.1f}x (target >= 10x at median error <= 1 mm)")
    if args.stage_samples > 0:
        _stage_benchmark(args)
    return 0


def _grasp_fit(cfg, scene, surface, rng):
    """The IK problem of a grasp's first fit, as the stage draws it: a pinch's pads
    ``PINCH_STANDOFF`` off the surface, a flat face's ``FLAT_STANDOFF``, otherwise ``STANDOFF``
    (where the curl closure starts)."""
    from stages.contacts.grasp import FLAT_STANDOFF, PINCH_STANDOFF, STANDOFF
    from stages.contacts.sample import Sample
    from stages.contacts.sampling import _flat_axes, _grasp_start_pose

    wrist, q, placed, point, normal, flat = _grasp_start_pose(
        cfg, scene, surface, rng, _flat_axes(surface)
    )
    standoff = PINCH_STANDOFF if not placed.all() else FLAT_STANDOFF if flat else STANDOFF
    goal = point + standoff * normal + scene.object_rest_pose[:3]
    return Sample(wrist, q, placed, goal, normal)


def _solver_table(args, cfg, mode, name, scene, surface, acc) -> None:
    """Batched vs mink on identical sampled targets of one mode, at that mode's iteration cap."""
    from pipeline.registry import item_rng
    from stages.contacts.draw import sample_targets
    from stages.contacts.solve import solve_samples

    mcfg = cfg.for_mode(mode)
    per_mode = max(args.stage_samples, cfg.chunk_size)
    if mode == "grasp":  # the grasp's IK is its fit (the closed pads are then their own targets)
        drawn = [_grasp_fit(cfg, scene, surface, item_rng(args.seed, i)) for i in range(per_mode)]
    else:
        drawn = [
            sample_targets(cfg, mode, scene, surface, item_rng(args.seed, i), acc.blocked)
            for i in range(per_mode)
        ]
    samples, chunk = drawn[: args.stage_samples], drawn[: cfg.chunk_size]
    n_mink = min(args.mink, len(samples))
    solve_samples(mcfg, samples[:2], "batched")
    solve_samples(mcfg, samples[:2], "mink")
    b, b_s = _timed(lambda: solve_samples(mcfg, samples, "batched"), args.repeat)
    c, c_s = _timed(lambda: solve_samples(mcfg, chunk, "batched"), args.repeat)
    m, m_s = _timed(lambda: solve_samples(mcfg, samples[:n_mink], "mink"), args.repeat)
    rows = [
        ("batched", len(samples), len(samples) / b_s, b.residual),
        ("batched (chunk size)", len(chunk), len(chunk) / c_s, c.residual),
    ]
    if mode == "grasp":
        one = lambda: [solve_samples(mcfg, [x], "batched") for x in samples]  # noqa: E731
        o, o_s = _timed(one, args.repeat)
        res = np.concatenate([r.residual for r in o])
        rows.append(("batched (1 per solve)", len(samples), len(samples) / o_s, res))
    rm = n_mink / m_s
    rows.append(("mink loop", n_mink, rm, m.residual))
    print(
        f"\ncontact targets ({name}, {'grasp fit' if mode == 'grasp' else mode}, align_weight "
        f"{cfg.align_weight}, ik_tol {cfg.ik_tol * 1e3:.1f} mm, max_iters "
        f"{mcfg.max_iters})"
    )
    print(
        "solver                  configs  configs/s/core  pad err med [mm]  "
        "pad err p95 [mm]  ratio vs mink"
    )
    for label, n, rate, res in rows:
        print(
            f"{label:22s}  {n:7d}  {rate:14.1f}  {np.median(res) * 1e3:16.3f}  "
            f"{np.percentile(res, 95) * 1e3:16.3f}  {rate / rm:12.1f}x"
        )


def _stage_benchmark(args) -> None:
    """Contacts-stage targets: solvers on identical sampled contact targets, acceptance rates."""
    import tempfile

    from pipeline.runner import RunSpec, run_stage
    from stages.contacts.chunk import WorkItem, object_context, run_chunk
    from stages.contacts.config import ContactsConfig
    from stages.decompose import stage as _decompose  # noqa: F401  (registers it)
    from stages.decompose.reader import object_dirs

    root = Path(__file__).resolve().parents[1]
    with tempfile.TemporaryDirectory() as tmp:
        sections = {"decompose": {"objects": list(args.objects)}}
        run_stage(RunSpec("decompose", sections, Path(tmp), root))
        objects = object_dirs(sorted((Path(tmp) / "decompose").glob("shard-*")))
        n = args.stage_samples
        cfg = ContactsConfig(push_samples=n, grasp_samples=n, hold_samples=n)
        # 1. solvers on identical contact targets (first object), per mode at the stage's own
        # iteration cap of that mode (cfg.for_mode): the batched solver on the benchmark's
        # samples and on a batch of the stage's chunk size, mink on a subset of the former;
        # grasp mode also one fit per batched solve, for reference: the stage solves all of a
        # chunk's samples in one batch in both modes, since a row's result is bit for bit
        # independent of its batch (tests/stages/ik/test_batch_independence.py)
        first = str(objects[sorted(objects)[0]] / "object.xml")
        scene, surface, acc = object_context(cfg, first)
        for mode in ("push", "grasp"):
            _solver_table(args, cfg, mode, sorted(objects)[0], scene, surface, acc)
        # 2. the whole stage per object: acceptance, independent tolerance check, CPU time of
        # the stage's path and (unless --no-reference) of the reference path in the same run
        # (eager grasp sampling, full mj_fwdPosition collision queries), rows compared
        print(
            "\nobject       mode   samples  accepted  rate   pads<=2mm&depth<=1mm  closure  "
            "s/config  ref s/config  speed-up  same rows  main rejections"
        )
        total_s, total_ref, total_n = Counter(), Counter(), Counter()
        accepted_total, eps_sum = Counter(), Counter()
        identical = True
        for obj in sorted(objects):
            xml = str(objects[obj] / "object.xml")
            object_context(cfg, xml)  # the scene is built once per object, outside the timing
            for mode in cfg.modes:
                item = WorkItem(obj, xml, mode, 0, cfg.samples(mode), 0)
                t = time.process_time()
                res = run_chunk(cfg, item)
                dt = time.process_time() - t
                ref_col, ratio_col, same_col = "-", "-", "-"
                if args.reference:
                    t = time.process_time()
                    ref = run_chunk(cfg, item, reference=True)
                    rt = time.process_time() - t
                    total_ref[mode] += rt
                    same = ref.rejected == res.rejected and all(
                        np.array_equal(ref.rows[k], res.rows[k]) for k in ref.rows
                    )
                    identical &= same
                    ref_col = f"{rt / cfg.samples(mode):.4f}"
                    ratio_col, same_col = f"{rt / dt:.1f}x", "yes" if same else "NO"
                total_s[mode] += dt
                total_n[mode] += cfg.samples(mode)
                rows = res.rows
                n = len(rows["config_id"])
                accepted_total[mode] += n
                eps_sum[mode] += float(rows["closure_quality"].sum())
                ok = np.all(
                    np.where(rows["in_contact"], np.abs(rows["surface_distance"]) <= 2e-3, True),
                    axis=1,
                ) & (rows["max_depth"] <= 1e-3)
                frac = f"{100 * ok.mean():.0f} %" if n else "-"
                closed = f"{100 * (rows['closure_quality'] > 0).mean():.0f} %" if n else "-"
                top = sorted(res.rejected.items(), key=lambda kv: -kv[1])[:3]
                print(
                    f"{obj:12s} {mode:5s}  {cfg.samples(mode):7d}  {n:8d}  "
                    f"{n / cfg.samples(mode):4.2f}  {frac:>20s}  {closed:>7s}  "
                    f"{dt / cfg.samples(mode):8.4f}  {ref_col:>12s}  {ratio_col:>8s}  "
                    f"{same_col:>9s}  " + ", ".join(f"{r} {k}" for r, k in top),
                    flush=True,
                )
        _projection(args, total_s, total_ref, total_n, accepted_total, eps_sum, identical)


def _projection(args, total_s, total_ref, total_n, accepted, eps_sum, identical) -> None:
    """Per-mode table and the full profile's projected CPU-hours (params.yaml's sample counts
    per object, :data:`FULL_OBJECTS` objects), for the stage's and the reference path."""
    import yaml

    root = Path(__file__).resolve().parents[1]
    params = yaml.safe_load((root / "params.yaml").read_text())
    full = params["profiles"]["full"]["contacts"]
    # the full profile's decompose keeps the default's scales unless it sets its own: every
    # object again at each scale (the stage's object count; FULL_OBJECTS counts YCB objects)
    scales = (
        params["profiles"]["full"]
        .get("decompose", {})
        .get("scales", params["decompose"].get("scales", []))
    )
    print(
        "\nmode   accepted/attempted  mean epsilon  CPU-s/sample  ref CPU-s/sample  speed-up  "
        "full samples  full CPU-h  ref full CPU-h"
    )
    hours = ref_hours = 0.0
    for mode in total_n:
        n = total_n[mode]
        per, ref = total_s[mode] / n, total_ref[mode] / n
        count = FULL_OBJECTS * full.get(f"{mode}_samples", 0)
        hours += count * per / 3600
        ref_hours += count * ref / 3600
        mean_eps = eps_sum[mode] / max(accepted[mode], 1)
        ref_cols = f"{ref:16.4f}  {ref / per:7.1f}x" if args.reference else f"{'-':>16s}  {'-':>8s}"
        print(
            f"{mode:5s}  {accepted[mode]:8d}/{n:<9d}  {mean_eps:12.4f}  {per:12.4f}  {ref_cols}  "
            f"{count:12d}  {count * per / 3600:9.2f}  "
            + (f"{count * ref / 3600:14.2f}" if args.reference else f"{'-':>14s}")
        )
    print(
        f"full profile contacts ({FULL_OBJECTS} objects x {full.get('push_samples')} push + "
        f"{full.get('grasp_samples')} grasp + {full.get('hold_samples')} hold samples): "
        f"{hours:.1f} CPU-h projected ({hours / 2:.1f} h on 2 cores); with the full profile's "
        f"decompose.scales {scales} ({FULL_OBJECTS * (1 + len(scales))} objects): "
        f"{hours * (1 + len(scales)):.1f} CPU-h"
        + (
            f"; reference path {ref_hours:.1f} CPU-h, ratio {ref_hours / hours:.1f}x; "
            f"rows {'identical' if identical else 'DIFFERENT'}"
            if args.reference
            else ""
        )
    )


if __name__ == "__main__":
    sys.exit(main())
