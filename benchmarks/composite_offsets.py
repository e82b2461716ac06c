"""Oracle wrist offsets on composite pairs (issue 28): is there a constant wrist translation,
added to the frozen Task-B policy's wrist action for the whole Task-B (concurrent) phase, at
which a pair (default PickCan+OpenMicrowave) succeeds with the object retained?

An upper bound on what a Task-B wrist residual could achieve by shifting the wrist alone. The
offset goes through the runtime's own Task-B residual path (:func:`stages.compose.acting.
compose_actions`): a constant :class:`~stages.compose.protocol.ResidualPolicy`
(:class:`ConstantResidual`) on the row's masked Task-B dimensions, ``u = offset / W`` on the
three wrist slides and 0 on the wrist rotations and released fingers, with the bounds' wrist
translation widened to ``W = max |offset|`` so that ``a_B + β ⊙ u = a_B + offset`` exactly.
The wrist slides move along the world axes (:mod:`stages.sim.wrist_mount`, the hand spec's
``wrist.joints``), so the offset is in world axes [m]; the fixture's yaw is within ±0.15 rad of
them. The row is Decomp. (masks, ``q_hold`` on the preserved joints) or Ours-ZS (plus the
trained stabilizer, with its trained mask and β), run as the same switches with
``b_residual="masked"`` and the constant residual; the offset-free row itself is the
baseline of the same run. The transition (the scripted wrist move) is not offset.

Per rollout, besides the runtime's record, a hook on every post-held step
(``HeldSlots.on_step``, as ``benchmarks.composite_trace``) records the fixture hinge's largest
angle in the concurrent stage, the first concurrent step at which the object touches the
fixture, the released fingertips' closest approach to the fixture's grip site, and the largest
deviation of the written wrist action from ``a_B + offset`` (a check of the route: 0).
Diagnostics (not rows of the paper): ``--continue-after-drop``: a drop no longer ends the
rollout (the step of the first drop is kept), so Task B's outcome with the object lost is seen
too; composite success is then Task B's success with no drop. ``--remove-object``: the object
is teleported out of the scene at Task B's start (it then falls freely; implies
``--continue-after-drop``), so Task B's own outcome in the composite scene, with the preserved
fingers where the row puts them, is seen. ``--ramp K``: the offset reached linearly over the
first K Task-B steps instead of at once. ``--row Frozen``: no masks (Task B writes every
finger), for the diagnostics.

The seed is a development stream (777001, as composite_trace), refused if it is a composite
evaluation seed.

Usage::

    python -m benchmarks.composite_offsets --data /tmp/study28/data \\
        --pairs PickCan+OpenMicrowave --row Decomp. --grid axes \\
        --dx -0.06 -0.03 0 0.03 0.06 --dy -0.06 -0.03 0 0.03 0.06 --dz -0.06 -0.03 0 0.03 0.06 \\
        --rollouts 8 --out offsets.json
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import itertools
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
import torch  # noqa: E402
from composite_probe import PROBE, ConstantResidual, Probed  # noqa: E402

import stages.compose.runtime as rt  # noqa: E402
from stages.compose.acting import ResidualBounds  # noqa: E402
from stages.compose.synthesis import get_method  # noqa: E402

ROWS = ("Decomp.", "Ours-ZS", "Frozen")  # Frozen: a diagnostic (no masks)
MODES = ("success", "dropped_during_b", "b_fail", "transition_fail", "init_fail")


def _row_kwargs(data: Path, compose: Path, pair: str, row: str) -> dict:
    """The row's stabilizer (Ours-ZS: the stabilize artifact's, with its trained mask) and the
    Task-B residual's bounds as the compose artifact trained them."""
    from stages.stabilize.reader import load_stabilizer

    task_a = pair.split("+")[0]
    kw: dict = {}
    if get_method(row).stabilizer:
        stab = load_stabilizer(sorted((data / "stabilize").glob("shard-*")), task_a)
        kw["stabilizer"] = stab
        kw["stabilizer_mask"] = (getattr(stab, "meta", None) or {}).get("finger_mask") or None
    return kw


def _bounds(data: Path, compose: Path) -> ResidualBounds:
    """The bounds the composite stage uses: the stabilizer's β as stabilize trained it, the
    Task-B residual's as compose did (defaults where a manifest lacks them)."""
    d = ResidualBounds()
    beta, env = d.stabilizer, {}
    for m in sorted((data / "stabilize").glob("shard-*/manifest.json")):
        beta = json.loads(m.read_text())["params"].get("stabilize", {}).get("env", {}).get("beta")
        beta = d.stabilizer if beta is None else beta
        break
    for m in sorted((compose / "compose").glob("shard-*/manifest.json")):
        env = json.loads(m.read_text())["params"].get("compose", {}).get("env", {}) or {}
        break
    return ResidualBounds(
        beta,
        env.get("beta_wrist_translation", d.wrist_translation),
        env.get("beta_wrist_rotation", d.wrist_rotation),
        env.get("beta_fingers", d.fingers),
        env.get("beta_fingers_full", d.fingers_full),
    )


def offsets_of(dx, dy, dz, grid: str) -> list[tuple[float, float, float]]:
    """The grid's offsets, the zero offset first: ``full`` every (dx, dy, dz), ``axes`` each
    axis's values with the other two at 0."""
    if grid == "full":
        pts = list(itertools.product(dx, dy, dz))
    else:
        pts = [(v, 0.0, 0.0) for v in dx] + [(0.0, v, 0.0) for v in dy]
        pts += [(0.0, 0.0, v) for v in dz]
    pts = [(0.0, 0.0, 0.0)] + [tuple(float(x) for x in p) for p in pts]
    return list(dict.fromkeys(pts))


def run_offset(world, pcfg, pair, row, offset, args, base_kw, bounds) -> dict:
    """One batch of ``args.rollouts`` rollouts at ``offset`` (None: the plain row)."""
    m = get_method(row)
    kw = dict(base_kw)
    b = bounds
    if offset is not None:
        off = np.asarray(offset, dtype=np.float64)
        w = float(np.abs(off).max())
        n_dims = int(world.mask.task_b_action.sum())  # the row's masked Task-B dimensions
        u = np.zeros(n_dims)
        if w > 0:
            u[:3] = off / w  # the wrist slides come first (the action's (p, r, q) layout)
            b = dataclasses.replace(bounds, wrist_translation=w)
        kw["b_residual"] = ConstantResidual(u, ramp=args.ramp)
        m = m._replace(name=f"{row}+offset", b_residual="masked")
        PROBE.offset = off
    else:
        PROBE.offset = np.zeros(3)
    PROBE.reset()
    t0, c0 = time.perf_counter(), time.process_time()
    recs = rt.run_composite(
        world,
        m,
        range(args.rollouts),
        args.seed,
        pcfg,
        num_envs=args.num_envs,
        transition_steps=args.transition,
        bounds=b,
        task_b_view=args.view,
        **kw,
    )
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    per = []
    for r in recs:
        p = dict(PROBE.data[r["rollout"]])
        for k in ("max_hinge", "tip_site_min"):
            if not np.isfinite(p[k]):
                p[k] = None
        per.append({**r, **p})
    return summarize(pair, row, offset, per, wall, cpu, args.continue_after_drop)


def summarize(pair, row, offset, per, wall, cpu, continued: bool) -> dict:
    if continued:  # the runtime did not see drops: judge them from the probe
        for r in per:
            dropped = r["drop_step"] is not None
            r["retained_throughout"] = r["init_ok"] and not dropped
            r["success"] = r["retained_throughout"] and r["task_b_success"]
            if dropped and r["failure_mode"] in ("", "b_fail"):
                r["failure_mode"] = (
                    "transition_fail" if r["drop_step"][0] == "transition" else "dropped_during_b"
                ) + ("(b_ok)" if r["task_b_success"] else "")
    modes = collections.Counter(r["failure_mode"] or "success" for r in per)
    hinges = [r["max_hinge"] for r in per if r["max_hinge"] is not None]
    touch = [r["first_fixture_touch"] for r in per if r["first_fixture_touch"] is not None]
    tips = [r["tip_site_min"] for r in per if r["tip_site_min"] is not None]
    return {
        "pair": pair,
        "row": row,
        "offset": None if offset is None else list(offset),
        "n": len(per),
        "success": sum(bool(r["success"]) for r in per),
        "retained": sum(bool(r["retained_throughout"]) for r in per),
        "task_b_success": sum(bool(r["task_b_success"]) for r in per),
        "modes": dict(modes),
        "max_hinge_mean": float(np.mean(hinges)) if hinges else None,
        "max_hinge_max": float(np.max(hinges)) if hinges else None,
        "progress_mean": float(np.mean([r["task_b_progress"] for r in per])),
        "fixture_touched": len(touch),
        "first_touch_median": float(np.median(touch)) if touch else None,
        "tip_site_min_median": float(np.median(tips)) if tips else None,
        "wrist_dev_max": max([r["wrist_dev"] for r in per] or [0.0]),
        "wall_s": wall,
        "cpu_s": cpu,
        "rollouts": per,
    }


def _fmt(x, spec):
    return "-" if x is None else format(x, spec)


def table(rows: list[dict], goal: float | None = None) -> str:
    lines = [
        f"| pair | row | offset dx,dy,dz [cm] | success/n | S_A | B success | max hinge mean / max "
        f"[rad]{'' if goal is None else f' (goal {goal})'} | B progress | obj-fixture touch n "
        f"(median step) | tip-grip min [cm] | modes | wall s |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        off = r["offset"]
        off = "none (row)" if off is None else ",".join(f"{v * 100:+.0f}" for v in off)
        modes = " ".join(f"{k}={v}" for k, v in sorted(r["modes"].items()))
        tip = r["tip_site_min_median"]
        lines.append(
            f"| {r['pair']} | {r['row']} | {off} | {r['success']}/{r['n']} | {r['retained']} | "
            f"{r['task_b_success']} | {_fmt(r['max_hinge_mean'], '.3f')} / "
            f"{_fmt(r['max_hinge_max'], '.3f')} | {r['progress_mean']:.2f} | "
            f"{r['fixture_touched']} ({_fmt(r['first_touch_median'], '.0f')}) | "
            f"{_fmt(None if tip is None else tip * 100, '.1f')} | {modes} | {r['wall_s']:.1f} |"
        )
    return "\n".join(lines)


def main(argv=None) -> None:
    from compose_env import _world
    from composite_rows import check_development_args, trained_view

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True, help="upstream + stabilize artifacts")
    ap.add_argument("--compose", type=Path, help="the tree whose compose manifest gives β")
    ap.add_argument("--pairs", nargs="+", default=["PickCan+OpenMicrowave"])
    ap.add_argument("--row", default="Decomp.", choices=ROWS)
    ap.add_argument("--dx", type=float, nargs="+", default=[0.0], help="world x offsets [m]")
    ap.add_argument("--dy", type=float, nargs="+", default=[0.0], help="world y offsets [m]")
    ap.add_argument("--dz", type=float, nargs="+", default=[0.0], help="world z offsets [m]")
    ap.add_argument("--grid", choices=("axes", "full"), default="full")
    ap.add_argument("--rollouts", type=int, default=8)
    ap.add_argument("--seed", type=int, default=777001, help="not a composite evaluation seed")
    ap.add_argument("--transition", type=int, default=25, help="transition steps")
    ap.add_argument("--num-envs", type=int, default=4)
    ap.add_argument("--view", help="Task-B view (measured, commanded); default: as trained")
    ap.add_argument(
        "--ramp", type=int, default=0, help="reach the offset linearly over this many B steps"
    )
    ap.add_argument("--no-baseline", action="store_true", help="skip the offset-free row")
    ap.add_argument("--continue-after-drop", action="store_true", help="diagnostic (docstring)")
    ap.add_argument(
        "--remove-object",
        action="store_true",
        help="diagnostic: the object taken out of the scene at Task B's start (implies "
        "--continue-after-drop): Task B's own outcome in the composite scene",
    )
    ap.add_argument(
        "--mask",
        help="diagnostic: this finger mask (1 = preserved for Task A, the hand's finger order) "
        "instead of the pair's chosen one; only with rows without a stabilizer",
    )
    ap.add_argument("--out", type=Path, help="results as JSON")
    a = ap.parse_args(argv)
    if a.mask is not None and get_method(a.row).stabilizer:
        sys.exit(f"--mask is for rows without a stabilizer (Decomp., Frozen), got {a.row}")
    check_development_args(a.pairs, a.rollouts, a.seed)
    torch.set_num_threads(1)
    compose = a.compose or a.data
    a.view = a.view or trained_view(compose)
    bounds = _bounds(a.data, compose)
    a.continue_after_drop = a.continue_after_drop or a.remove_object
    PROBE.continue_after_drop, PROBE.remove_object = a.continue_after_drop, a.remove_object
    rt.HeldSlots = Probed  # the runtime's slots with the hook
    offsets = ([] if a.no_baseline else [None]) + offsets_of(a.dx, a.dy, a.dz, a.grid)
    results = []
    t_start = time.perf_counter()
    print(f"bounds={bounds} view={a.view} seed={a.seed} offsets={len(offsets)}", flush=True)
    goal = None
    for pair in a.pairs:
        world, pcfg = _world(a.data, pair)
        if a.mask is not None:
            world = _with_mask(world, a.mask)
        goal = world.scene.fixture.goal
        kw = _row_kwargs(a.data, compose, pair, a.row)
        for off in offsets:
            r = run_offset(world, pcfg, pair, a.row, off, a, kw, bounds)
            results.append(r)
            print(table([r], goal).splitlines()[-1], flush=True)
            if a.out is not None:
                _write(a, bounds, results, t_start)
    print()
    print(table(results, goal))
    print(f"total wall {time.perf_counter() - t_start:.1f} s")
    if a.out is not None:
        _write(a, bounds, results, t_start)


def _with_mask(world, mask: str):
    """``world`` with its chosen mask replaced by ``mask`` (a one-line exit if malformed)."""
    from stages.release.reader import PairMask, expand_mask, parse_mask

    hand = world.scene.scene.hand
    try:
        am = expand_mask(hand, parse_mask(mask, len(hand.fingers)))
    except ValueError as e:
        sys.exit(f"--mask {mask!r}: {e}")
    return world._replace(
        mask=PairMask(world.task_a, world.task_b, mask, am.task_a, am.task_b, "--mask")
    )


def _write(a, bounds, results, t_start) -> None:
    cfg = {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(a).items()}
    a.out.write_text(
        json.dumps(
            {
                "args": cfg,
                "bounds": dataclasses.asdict(bounds),
                "frame": "world axes (the wrist slides), added to a_B's wrist translation",
                "wall_s": time.perf_counter() - t_start,
                "results": results,
            },
            indent=1,
            default=float,
        )
    )


if __name__ == "__main__":
    main()
