"""Why the held object drops during Task B: the Decomp. row (masks, no residuals) under
physical interventions, on the default run's artifacts (issue 28).

Each variant changes one thing in the composite environment only (Task A and its held state are
untouched) and reruns the same rollouts (same seeds) of ``run_composite``:

- ``base``: as the composite stage runs it;
- ``squeeze=D``: the preserved fingers' held targets ``D`` rad further closed (away from the open
  pose): is the grip too weak?
- ``cone=elliptic``, ``impratio=R``, ``condim=N`` (the object's geoms; 6: torsional and
  rolling friction too): does the soft pyramidal contact (impratio 1) let the object creep?
- ``fixture_off``: the object does not collide with the fixture (the hand still does): is the
  fixture knocking it out?
- ``obs_open``: the frozen Task-B policy sees its preserved fingers at the open pose it was
  trained from, not curled around the object: is its observation out of distribution?

Tokens combine with ``,``: ``cone=elliptic,impratio=10``.

The table gives per pair and variant the rollouts by outcome (success, dropped during B, B-fail,
transition drop) and the share whose object touched the fixture / the table after the hold
(the runtime's ``object_touched``).

Usage::

    python -m benchmarks.composite_drops --data /tmp/repro10/data --rollouts 6
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

VARIANTS = (
    "base",
    "squeeze=0.2",
    "cone=elliptic",
    "impratio=10",
    "cone=elliptic,impratio=10",
    "cone=elliptic,impratio=10,condim=6",
    "fixture_off",
    "obs_open",
)
FLAGS = ("base", "fixture_off", "obs_open")
VALUED = {"squeeze": float, "cone": str, "impratio": float, "condim": int}


def parse_variant(variant: str) -> dict:
    """``"cone=elliptic,impratio=10"`` -> ``{"cone": "elliptic", "impratio": 10.0}``.

    Raises:
        ValueError: an unknown token (the message names the valid ones).
    """
    out: dict = {}
    for tok in variant.split(","):
        key, _, value = tok.partition("=")
        if tok in FLAGS:
            out[tok] = True
        elif key in VALUED and value:
            out[key] = VALUED[key](value)
            if key == "cone" and value not in ("pyramidal", "elliptic"):
                raise ValueError(f"cone must be pyramidal or elliptic, got {value!r}")
        else:
            raise ValueError(
                f"unknown variant token {tok!r}; valid: {', '.join(FLAGS)}, "
                + ", ".join(f"{k}=<{t.__name__}>" for k, t in VALUED.items())
            )
    return out


PAIRS = (
    "GraspBall+OpenDoor",
    "GraspBall+PushButton",
    "PickStick+OpenMicrowave",
    "PickCan+OpenDoor",
    "PickCan+TurnOnSwitch",
    "PourMug+TurnOnSwitch",
)


def _pool_class(variant: str):
    """A subclass of the composite pool that applies ``variant`` to its models."""
    from stages.compose.vec_env import CompositeVecEnv

    v = parse_variant(variant)
    squeeze = v.get("squeeze", 0.0)

    class Pool(CompositeVecEnv):
        built = False

        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            Pool.built = True
            for m in self.models:
                if v.get("cone") == "elliptic":
                    m.opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
                if "impratio" in v:
                    m.opt.impratio = v["impratio"]
                if "condim" in v:
                    m.geom_condim[self.cs.object_geom] = v["condim"]
                if v.get("fixture_off"):
                    # fixture geoms collide with the hand (contype 6 -> bit 2) but not with
                    # the object or the table (contype/conaffinity 1)
                    m.geom_contype[self.cs.fixture_geom] = 16
                    m.geom_conaffinity[self.cs.fixture_geom] = 2

        def mark_held(self, i, q_hold):
            if squeeze:
                q_hold = q_hold.copy()
                j = 6 + self.preserved
                closing = np.sign(q_hold[j] - self.open_q[self.preserved])
                q_hold[j] = np.clip(q_hold[j] + squeeze * closing, self.lo[j], self.hi[j])
            super().mark_held(i, q_hold)

    return Pool


@contextlib.contextmanager
def _variant(world, variant: str):
    from stages.compose import slots, terms

    # the slot loop (stages.compose.slots) builds the pool and the Task-B observations
    saved = slots.CompositeVecEnv, slots.task_b_obs
    pool_class = slots.CompositeVecEnv = _pool_class(variant)
    if parse_variant(variant).get("obs_open"):
        preserved = np.flatnonzero(world.mask.task_a_action[6:])
        open_q = world.scene.scene.hand.pose_vector("open")

        def obs(cs, data):
            o = terms.task_b_obs(cs, data).copy()
            o[6 + preserved] = open_q[preserved]
            return o

        slots.task_b_obs = obs
    try:
        yield pool_class
    finally:
        slots.CompositeVecEnv, slots.task_b_obs = saved


def run(data: Path, pairs, variants, rollouts: int, seed: int) -> list[dict]:
    from compose_env import _world

    from stages.compose.runtime import run_composite

    rows = []
    for pair in pairs:
        world, pcfg = _world(data, pair)
        for v in variants:
            t0 = time.process_time()
            with _variant(world, v) as pool_class:
                recs = run_composite(world, "Decomp.", range(rollouts), seed, pcfg, num_envs=4)
            if not pool_class.built:  # the runtime no longer builds its pool where we patch
                raise RuntimeError(f"variant {v!r} was not applied: the runtime built no pool")
            held = [r for r in recs if r["init_ok"]]
            modes = collections.Counter(r["failure_mode"] or "success" for r in recs)
            touched = [r["object_touched"].split("+") for r in held]
            rows.append(
                {
                    "pair": pair,
                    "mask": world.mask.mask,
                    "variant": v,
                    "n": len(recs),
                    **{k: modes.get(k, 0) for k in ("success", "dropped_during_b", "b_fail")},
                    "transition_fail": modes.get("transition_fail", 0),
                    "fixture": np.mean(["fixture" in t for t in touched]) if held else np.nan,
                    "table": np.mean(["table" in t for t in touched]) if held else np.nan,
                    "progress": float(np.mean([r["task_b_progress"] for r in recs])),
                    "b_steps": float(np.mean([r["task_b_steps"] for r in recs])),
                    "cpu_s": time.process_time() - t0,
                }
            )
            print(_line(rows[-1]), flush=True)
    return rows


def _line(r: dict) -> str:
    return (
        f"| {r['pair']} | {r['mask']} | {r['variant']} | {r['n']} | {r['success']} | "
        f"{r['dropped_during_b']} | {r['b_fail']} | {r['transition_fail']} | "
        f"{100 * r['fixture']:.0f} | {100 * r['table']:.0f} | {r['progress']:.2f} | "
        f"{r['b_steps']:.0f} | {r['cpu_s']:.1f} |"
    )


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True, help="a default-profile data tree")
    ap.add_argument("--pairs", nargs="+", default=list(PAIRS), help="TaskA+TaskB pairs")
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS))
    ap.add_argument("--rollouts", type=int, default=6)
    ap.add_argument("--seed", type=int, default=12345, help="not an evaluation seed")
    args = ap.parse_args(argv)
    for v in args.variants:
        try:
            parse_variant(v)
        except ValueError as e:
            sys.exit(str(e))
    print(
        "| pair | mask | variant | n | success | dropped during B | B-fail | transition drop | "
        "touched fixture % | touched table % | B progress | B steps | CPU s |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    run(args.data, args.pairs, args.variants, args.rollouts, args.seed)


if __name__ == "__main__":
    main()
