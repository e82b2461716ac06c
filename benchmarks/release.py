"""Benchmark: release trials per second against the raw ``mj_step`` rate of the same scene.

Builds the procedural ball (decompose, in a temporary directory), makes held states from IK
seed grasps (:mod:`stages.held_states.seed_grasps`), then runs release trials over all 32
finger masks (:func:`stages.release.trials.run_trial`: exact restore, finger opening, random
pushes, judging). In the same run it measures plain ``mj_step`` on the same model from a held
state with the controls fixed. The ratio ``trial steps/s / raw steps/s`` is the share of the
raw physics rate the trial loop keeps (restore, control updates, contact-force evaluation
and the end-of-trial free-range sweep of the released joints are the overhead).

Usage:
    python -m benchmarks.release [--trials 64] [--states 4]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np

from pipeline.runner import RunSpec, run_stage
from stages.contacts.config import SceneConfig
from stages.decompose.stage import object_dirs
from stages.held_states.config import HeldStatesConfig
from stages.held_states.library import GraspConfigs
from stages.held_states.seed_grasps import seed_grasps
from stages.held_states.stage import _scene_tools, plan_items, run_attempts
from stages.release.config import TrialParams
from stages.release.masks import all_masks
from stages.release.trials import run_trial

REPO = Path(__file__).resolve().parents[1]


def held_states(tmp: Path, count: int):
    import stages.decompose.stage  # noqa: F401  (registers the stage)

    (rep,) = run_stage(RunSpec("decompose", {"decompose": {"objects": ["ball"]}}, tmp, REPO))
    objects = object_dirs([rep.path])
    scene_cfg = SceneConfig()
    xml = str(objects["ball"] / "object.xml")
    scene, fmap, fingerprint = _scene_tools(scene_cfg, xml)
    g = seed_grasps(scene, "sphere", (0.0365,), count, np.random.default_rng(0), standoff=0.006)
    grasps = {"ball": GraspConfigs(np.arange(count), g.hand_q, g.object_pose, g.in_contact)}
    cfg = HeldStatesConfig(skills=("GraspBall",), max_attempts=count, chunk_size=count)
    (item,) = plan_items(cfg, objects, grasps, scene_cfg)
    _, stored = run_attempts(cfg, item)
    if not stored:
        raise SystemExit("no held state passed; nothing to benchmark")
    return scene, fmap, fingerprint, stored


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=64, help="release trials to time")
    parser.add_argument("--states", type=int, default=4, help="grasps tried for held states")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        scene, fmap, fingerprint, stored = held_states(Path(tmp), args.states)
    model = scene.model
    params = TrialParams()
    masks = all_masks()
    dt = model.opt.timestep
    steps_per_trial = int(round(params.horizon_seconds / dt)) + int(
        round(params.settle_seconds / dt)
    )
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    retained = 0
    t0 = time.perf_counter()
    for k in range(args.trials):
        s = stored[k % len(stored)]
        out = run_trial(
            scene, fmap, data, s["state"], s["reference"], fingerprint, masks[k % 32], params, rng
        )
        retained += out.retained
    trial_seconds = time.perf_counter() - t0

    from stages.held_states.states import restore_state

    raw = mujoco.MjData(model)
    n_raw = steps_per_trial * max(1, args.trials // 4)
    restore_state(model, raw, stored[0]["state"])
    t0 = time.perf_counter()
    for _ in range(n_raw):
        mujoco.mj_step(model, raw)
    raw_seconds = time.perf_counter() - t0

    trial_rate = args.trials / trial_seconds
    trial_steps = trial_rate * steps_per_trial
    raw_rate = n_raw / raw_seconds
    rows = [
        ("release trials / s", f"{trial_rate:10.1f}"),
        ("steps per trial", f"{steps_per_trial:10d}"),
        ("trial-loop steps / s", f"{trial_steps:10.0f}"),
        ("raw mj_step / s (same scene, held)", f"{raw_rate:10.0f}"),
        ("ratio trial-loop / raw", f"{trial_steps / raw_rate:10.3f}"),
        ("raw-rate bound on trials / s", f"{raw_rate / steps_per_trial:10.1f}"),
        ("retained (all masks mixed)", f"{retained / args.trials:10.2f}"),
    ]
    width = max(len(r[0]) for r in rows)
    print(f"release benchmark: {args.trials} trials, {len(stored)} held states, 1 core")
    for name, value in rows:
        print(f"  {name:<{width}}  {value}")


if __name__ == "__main__":
    main()
