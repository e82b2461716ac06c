"""The scripted Task-B expert inside the composite runtime (issue 28): can a pair's Task B be
done with Task A's object held, by a controller that reads the fixture's true geometry?

A privileged bound, not a row of the paper. The frozen Task-B policy of a row is replaced by
the skill's scripted expert (:mod:`stages.primitives.task_b_experts`), one per rollout, planned
at Task B's start from the composite scene (its grip site, hinge, the hand where the transition
left it). Its action goes through the row's own synthesis, so the masks still keep Task B off
the preserved fingers (Decomp.), and Ours-ZS's stabilizer still runs on them. ``--dx/--dy/--dz``
shift the expert's grip target by a constant world offset [m] (the whole Task-B phase); each
offset is one batch. The expert's hook point is the usual ff-mf-rf one (``--hook`` changes it).

Per rollout, the hook of ``benchmarks.composite_offsets`` records the largest hinge angle and
the first object-fixture contact; the table gives successes and failure modes per pair, row and
offset.

The seed is a development stream (777001), refused if it is a composite evaluation seed.

Usage::

    python -m benchmarks.composite_expert --data /tmp/study28/data \\
        --pairs PickCan+OpenMicrowave GraspBall+OpenMicrowave --rows Decomp. Ours-ZS \\
        --dx 0 -0.015 -0.02 --rollouts 16
"""

from __future__ import annotations

import argparse
import collections
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
import torch  # noqa: E402
from composite_offsets import ROWS, _bounds, _row_kwargs  # noqa: E402
from composite_probe import PROBE, Probed  # noqa: E402

import stages.compose.runtime as rt  # noqa: E402
from stages.compose.synthesis import get_method  # noqa: E402
from stages.primitives import task_b_experts  # noqa: E402
from stages.primitives.registry import expert_class  # noqa: E402


class _ExpertView:
    """What a Task-B expert reads of a :class:`~stages.primitives.task_b_env.FixtureEnv`, served
    from one composite environment of the pool, with the grip site shifted by ``offset``."""

    locked = None  # the expert plans its own posture on every finger; the masks do the rest

    def __init__(self, pool, i: int, pose, control_dt: float, offset: np.ndarray):
        cs = pool.cs
        self.pool, self.i, self.offset = pool, i, offset
        self.pose, self.control_dt = np.asarray(pose, dtype=np.float64), float(control_dt)
        self.scene, self.fixture, self._dadr = cs.scene, cs.fixture, cs.fixture_dadr

    @property
    def data(self):
        return self.pool.datas[self.i]

    def site_pos(self) -> np.ndarray:
        return self.data.site_xpos[self.pool.cs.fixture_site] + self.offset

    @property
    def q(self) -> float:
        return float(self.data.qpos[self.pool.cs.fixture_qadr])


class ExpertSlots(Probed):
    """The runtime's slots (with the probe's hook) whose Task-B actions are the expert's."""

    control_dt = 0.02
    offset = np.zeros(3)

    def __init__(self, *a, **k):
        super().__init__(*a, **k)
        self.experts: dict[int, tuple] = {}

        def act_b(hist, rows):
            out = np.stack([e.act(view) for e, view in (self.experts[i] for i in rows)])
            self._last_ab = out.copy()
            return out

        self.pol_b.act = act_b

    def _begin_b(self, i):
        super()._begin_b(i)
        s = self.slots[i]
        # the pose _begin_b placed the fixture at (the same generator, the same draw)
        pose = self.world.scene.fixture.poses.sample(np.random.default_rng(s.seed_pose))
        view = _ExpertView(self.pool, i, pose, self.control_dt, self.offset)
        expert = expert_class(self.world.task_b)()
        expert.reset(view)
        self.experts[i] = (expert, view)


def main(argv=None) -> None:
    from compose_env import _world
    from composite_rows import check_development_args

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True, help="upstream + stabilize artifacts")
    ap.add_argument("--pairs", nargs="+", default=["PickCan+OpenMicrowave"])
    ap.add_argument("--rows", nargs="+", default=["Decomp."], choices=ROWS)
    ap.add_argument("--dx", type=float, nargs="+", default=[0.0], help="world x offsets [m]")
    ap.add_argument("--dy", type=float, default=0.0, help="world y offset [m]")
    ap.add_argument("--dz", type=float, default=0.0, help="world z offset [m]")
    ap.add_argument("--hook", default="ff,mf,rf", help="the hook expert's hook fingers")
    ap.add_argument("--rollouts", type=int, default=16)
    ap.add_argument("--seed", type=int, default=777001, help="not a composite evaluation seed")
    ap.add_argument("--transition", type=int, default=25, help="transition steps")
    ap.add_argument("--num-envs", type=int, default=4)
    a = ap.parse_args(argv)
    check_development_args(a.pairs, a.rollouts, a.seed)
    if a.num_envs < 1:
        sys.exit(f"--num-envs must be >= 1, got {a.num_envs}")
    hook = tuple(a.hook.split(","))
    fingers = ("ff", "mf", "rf", "lf")
    if not hook or any(f not in fingers for f in hook) or len(set(hook)) != len(hook):
        sys.exit(f"--hook {a.hook!r}: comma-separated distinct fingers of {', '.join(fingers)}")
    for stage in ("release", "stabilize", "primitives"):
        if not (a.data / stage).is_dir():
            sys.exit(f"{a.data / stage}: missing; --data needs the upstream artifacts")
    task_b_experts._HOOK_FINGERS = hook
    torch.set_num_threads(1)
    PROBE.continue_after_drop = False
    rt.HeldSlots = ExpertSlots
    bounds = _bounds(a.data, a.data)
    print("| pair | row | offset [cm] | success | failure modes | hinge max, median [rad] |")
    print("|---|---|---|---|---|---|")
    t0 = time.perf_counter()
    for pair in a.pairs:
        world, pcfg = _world(a.data, pair)
        ExpertSlots.control_dt = float(pcfg.env.control_dt)
        for row in a.rows:
            kw = _row_kwargs(a.data, a.data, pair, row)
            for dx in a.dx:
                ExpertSlots.offset = np.array([dx, a.dy, a.dz])
                PROBE.reset()
                recs = rt.run_composite(
                    world,
                    get_method(row),
                    range(a.rollouts),
                    a.seed,
                    pcfg,
                    num_envs=a.num_envs,
                    transition_steps=a.transition,
                    bounds=bounds,
                    task_b_view="measured",
                    **kw,
                )
                modes = collections.Counter(r["failure_mode"] or "success" for r in recs)
                hinge = [PROBE.data[r["rollout"]]["max_hinge"] for r in recs]
                hinge = [h for h in hinge if np.isfinite(h)]
                off = ",".join(f"{100 * v:+.1f}" for v in ExpertSlots.offset)
                fails = " ".join(f"{k}={v}" for k, v in sorted(modes.items()) if k != "success")
                print(
                    f"| {pair} | {row} | {off} | {modes['success']}/{len(recs)} | {fails or '-'} "
                    f"| {max(hinge, default=0):.2f}, {np.median(hinge) if hinge else 0:.2f} |",
                    flush=True,
                )
    print(f"total wall {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
