"""Benchmark: release trials per second against the raw ``mj_step`` rate of the same scene.

Builds the procedural ball (decompose, in a temporary directory), makes held states from IK
seed grasps (:mod:`stages.held_states.seed_grasps`), then runs release trials over all 32
finger masks (:func:`stages.release.trials.run_trial`: exact restore, finger opening, random
pushes, judging). In the same run, back to back in each repetition, it measures plain
``mj_step`` on the same model from the same held states with the controls fixed, for as
many steps. The ratio ``trial steps/s / raw steps/s`` is the share of the raw physics rate
the trial loop keeps (restore, control updates, contact-force evaluation and the
end-of-trial free-range sweep of the released joints are the overhead). Times are CPU
seconds of this process (``time.process_time``), so other load on the machine moves both
numbers alike; the median over the repetitions is reported.

Usage:
    python -m benchmarks.release [--trials 32] [--states 4] [--reps 5]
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
from stages.decompose.reader import object_dirs
from stages.held.scene import scene_tools
from stages.held.states import restore_state
from stages.held_states.config import HeldStatesConfig
from stages.held_states.library import GraspConfigs
from stages.held_states.seed_grasps import seed_grasps
from stages.held_states.stage import plan_items, run_attempts
from stages.release.config import TrialParams
from stages.release.masks import all_masks
from stages.release.trials import HeldStart, TrialScene, run_trial

REPO = Path(__file__).resolve().parents[1]


def held_states(tmp: Path, count: int):
    import stages.decompose.stage  # noqa: F401  (registers the stage)

    (rep,) = run_stage(RunSpec("decompose", {"decompose": {"objects": ["ball"]}}, tmp, REPO))
    objects = object_dirs([rep.path])
    scene_cfg = SceneConfig()
    xml = str(objects["ball"] / "object.xml")
    scene, fmap, fingerprint = scene_tools(scene_cfg, xml)
    g = seed_grasps(scene, "sphere", (0.0365,), count, np.random.default_rng(0), standoff=0.006)
    grasps = {"ball": GraspConfigs(np.arange(count), g.hand_q, g.object_pose, g.in_contact)}
    cfg = HeldStatesConfig(skills=("GraspBall",), max_attempts=count, chunk_size=count)
    (item,) = plan_items(cfg, objects, grasps, scene_cfg)
    _, stored = run_attempts(cfg, item)
    if not stored:
        raise SystemExit("no held state passed; nothing to benchmark")
    return scene, fmap, fingerprint, stored


class _Inputs:
    """on_step recorder of the ctrl and applied forces each step of a trial ran with."""

    def __init__(self):
        self.rows: list[np.ndarray] = []

    def __call__(self, data: mujoco.MjData) -> None:
        self.rows.append(np.concatenate([data.ctrl, data.xfrc_applied.reshape(-1)]))


def _run(scene, fmap, fingerprint, stored, n, params, masks, record=False):
    """``n`` release trials as the stage runs them: (CPU s, wall s, retained, inputs, ends)."""
    data = mujoco.MjData(scene.model)
    rng = np.random.default_rng(0)
    retained, inputs, ends = 0, [], []
    c0, t0 = time.process_time(), time.perf_counter()
    for k in range(n):
        s = stored[k % len(stored)]
        rec = _Inputs() if record else None
        out = run_trial(
            # the stage passes its cached scene's fingerprint as the model's
            TrialScene(scene, fmap, model_print=fingerprint),
            data,
            HeldStart(s["state"], s["reference"], fingerprint),
            masks[k % len(masks)],
            params,
            rng,
            on_step=rec,
        )
        retained += out.retained
        if record:
            inputs.append(np.array(rec.rows))
            ends.append(data.qpos.copy())
    return time.process_time() - c0, time.perf_counter() - t0, retained, inputs, ends


def _replay_setup(scene, stored, n, inputs):
    """Initial states, warm starts and per-step inputs of the ``n`` trials for ``rollout``."""
    model = scene.model
    data = mujoco.MjData(model)
    full = mujoco.mjtState.mjSTATE_FULLPHYSICS
    states, warm = [], []
    for k in range(n):
        restore_state(model, data, stored[k % len(stored)]["state"])
        x = np.empty(mujoco.mj_stateSize(model, full))
        mujoco.mj_getState(model, data, x, full)
        states.append(x)
        warm.append(data.qacc_warmstart.copy())
    return np.array(states), np.array(warm), np.array(inputs)


def _replay(scene, setup) -> tuple[float, float, np.ndarray]:
    """The same trials' physics, stepped by ``mujoco.rollout`` (C, no Python per step): CPU s,
    wall s and the final states."""
    from mujoco import rollout

    model = scene.model
    states, warm, control = setup
    spec = mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_XFRC_APPLIED
    data = mujoco.MjData(model)
    c0, t0 = time.process_time(), time.perf_counter()
    out, _ = rollout.rollout(
        model, data, states, control, control_spec=spec, initial_warmstart=warm
    )
    return time.process_time() - c0, time.perf_counter() - t0, out[:, -1, 1 : 1 + model.nq]


def _held(scene, stored, n, steps) -> tuple[float, float]:
    """CPU and wall seconds of ``n * steps`` plain ``mj_step`` calls from the held states with
    the controls fixed and no pushes (the fingers keep holding; restoring is not timed)."""
    model = scene.model
    raw = mujoco.MjData(model)
    cpu = wall = 0.0
    for k in range(n):
        restore_state(model, raw, stored[k % len(stored)]["state"])
        c0, t0 = time.process_time(), time.perf_counter()
        for _ in range(steps):
            mujoco.mj_step(model, raw)
        cpu += time.process_time() - c0
        wall += time.perf_counter() - t0
    return cpu, wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=32, help="release trials per repetition")
    parser.add_argument("--states", type=int, default=4, help="grasps tried for held states")
    parser.add_argument("--reps", type=int, default=5, help="repetitions (the median is reported)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        scene, fmap, fingerprint, stored = held_states(Path(tmp), args.states)
    params = TrialParams()
    masks = all_masks()
    n = args.trials
    *_, inputs, ends = _run(scene, fmap, fingerprint, stored, n, params, masks, record=True)
    steps = len(inputs[0])
    setup = _replay_setup(scene, stored, n, inputs)
    if not np.array_equal(_replay(scene, setup)[2], np.array(ends)):
        raise SystemExit("the rollout replay does not reproduce the trials; no fair baseline")
    print(
        f"release benchmark: {n} trials x {args.reps} repetitions, {len(stored)} held states, "
        f"{steps} steps per trial, 1 core. CPU seconds (process_time), all three back to back "
        "in each repetition. replay: the same trials' physics (same states, ctrl and pushes, "
        "bit for bit) stepped by mujoco.rollout; held: mj_step from the held states, controls "
        "fixed"
    )
    cols = ("rep", "trials/s", "trial steps/s", "replay steps/s", "ratio", "held steps/s", "ratio")
    print("  " + "  ".join(f"{c:>14}" for c in cols))
    table = []
    retained = 0
    for rep in range(args.reps):
        cpu, wall, retained, *_ = _run(scene, fmap, fingerprint, stored, n, params, masks)
        r_cpu, r_wall, _ = _replay(scene, setup)
        h_cpu, _ = _held(scene, stored, n, steps)
        total = n * steps
        row = (n / cpu, total / cpu, total / r_cpu, r_cpu / cpu, total / h_cpu, h_cpu / cpu)
        table.append(row + (r_wall / wall,))
        print(f"  {rep:>14}  " + "  ".join(f"{v:14.3f}" if v < 10 else f"{v:14.0f}" for v in row))
    med = np.median(np.array(table), axis=0)
    print(
        f"  {'median':>14}  " + "  ".join(f"{v:14.3f}" if v < 10 else f"{v:14.0f}" for v in med[:6])
    )
    print(
        f"  ratio trial loop / raw mj_step of the same trials (median of {args.reps}): {med[3]:.3f}"
    )
    print(f"  same ratio in wall-clock time (median): {med[6]:.3f}")
    print(f"  ratio trial loop / held-state mj_step (the older baseline): {med[5]:.3f}")
    print(f"  retained (all masks mixed): {retained / n:.2f}")


if __name__ == "__main__":
    main()
