"""Benchmark: the batched IK's kinematics in NumPy (``stages.ik.kinematics``) vs Pinocchio
(``stages.ik.pin_kinematics``), on the problems and batch sizes the stages solve.

Problems (dexforge_right, hand-only tabletop scene): ``contacts`` (the stage's all-finger
problem, ``problem_for`` with the default config: 6 wrist + 22 finger dofs, pad centre and
alignment point per finger, 10 targets; one call of the batched solver per chunk of 256
samples, 60 iterations, 150 in grasp mode) and ``synthesize`` (``hand_ik_problem``: 28 dofs, the
5 pad sites; one call per push with 2 sigmas x ~10 frames = ~20 rows, 50 iterations). Batch
sizes 1, 8, 20, 64, 256 cover both, and the solver's shrinking active set in between.

Part 1, per problem and batch size, CPU microseconds per configuration (one thread, best of 3
runs of about 0.2 s each; NumPy/Pinocchio measured alternately in the same run):
  numpy fk      ``forward_kinematics`` (points, axes, anchors): what every solver iteration runs
  numpy fk+jac  that plus ``jacobians_from``
  pin fk        Pinocchio ``forward_kinematics``, the same interface
  pin fk+jac    ``points_and_jacobians``: points and Jacobians from one ``computeJointJacobians``
Part 2, the whole ``solve_batched`` with its kinematics swapped for Pinocchio's (patched in
this process only): CPU time, the ratio, and how far the results move (joint values, tip errors,
iterations, convergence flags). Part 3: the cost of the torque features of ``stages.sim.dynamics``.

Run from the repository root:  python -m benchmarks.ik_pinocchio [--seed 0] [--quick]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import time  # noqa: E402
from contextlib import contextmanager, nullcontext  # noqa: E402

import numpy as np  # noqa: E402

from stages.ik import batched  # noqa: E402
from stages.ik import kinematics as numpy_kin  # noqa: E402
from stages.ik import pin_kinematics as pin_kin  # noqa: E402

HAND = "dexforge_right"
BATCHES = (1, 8, 20, 64, 256)
SOLVES = {"contacts": (256, 60), "synthesize": (20, 50)}  # rows, iterations per call


def _problems():
    from stages.contacts.config import ContactsConfig
    from stages.contacts.solve import problem_for
    from stages.ik.hand import hand_scene
    from stages.synthesize.config import SynthesizeConfig
    from stages.synthesize.labels import hand_ik_problem

    cfg = ContactsConfig()
    scene = hand_scene(HAND)
    contacts = problem_for(cfg, np.ones(len(scene.hand.fingers), dtype=bool))
    return {"contacts": contacts, "synthesize": hand_ik_problem(scene, SynthesizeConfig()).problem}


def _random_q(problem, rng, batch):
    lower, upper = np.maximum(problem.lower, -1.0), np.minimum(problem.upper, 1.0)
    return rng.uniform(lower, upper, size=(batch, problem.n_dof))


def _cpu_us(fn, rows: int, budget: float = 0.2, runs: int = 3) -> float:
    """Best CPU time per row [us] over ``runs`` runs of about ``budget`` seconds each."""
    fn()  # warm-up (plan/model caches)
    start = time.process_time()
    fn()
    once = max(time.process_time() - start, 1e-6)
    reps = max(1, int(budget / once))
    best = np.inf
    for _ in range(runs):
        start = time.process_time()
        for _ in range(reps):
            fn()
        best = min(best, (time.process_time() - start) / reps)
    return best / rows * 1e6


def _table(header, rows):
    cells = [header, *rows]
    widths = [max(len(str(r[i])) for r in cells) for i in range(len(header))]
    lines = ["  ".join(str(c).rjust(w) for c, w in zip(r, widths, strict=True)) for r in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    print("\n".join(lines))


def _variants(problem, q):
    """The four kinematics calls of Part 1 on one problem and batch."""

    def numpy_fk_jac():
        return numpy_kin.jacobians_from(problem, numpy_kin.forward_kinematics(problem, q))

    return {
        "np_fk": lambda: numpy_kin.forward_kinematics(problem, q),
        "np_fkj": numpy_fk_jac,
        "pin_fk": lambda: pin_kin.forward_kinematics(problem, q),
        "pin_fkj": lambda: pin_kin.points_and_jacobians(problem, q),
    }


def kinematics_table(problems, rng, budget):
    rows = []
    for name, problem in problems.items():
        for b in BATCHES:
            calls = _variants(problem, _random_q(problem, rng, b))
            t = {key: _cpu_us(fn, b, budget) for key, fn in calls.items()}
            rows.append(
                [name, b]
                + [f"{t[k]:.1f}" for k in ("np_fk", "np_fkj", "pin_fk", "pin_fkj")]
                + [f"{t['np_fkj'] / t['pin_fkj']:.2f}"]
            )
    print("Part 1: kinematics, CPU us per configuration (one thread, best of 3)")
    _table(
        ["problem", "batch", "numpy fk", "numpy fk+jac", "pin fk", "pin fk+jac", "np/pin fk+jac"],
        rows,
    )


def _pin_forward(problem, q):
    return pin_kin.points_and_jacobians(problem, q)


def _pin_jacobians(problem, kin):
    return kin.jac


@contextmanager
def pinocchio_in_solver():
    """``solve_batched`` with Pinocchio's points and Jacobians (this process only)."""
    saved = batched.forward_kinematics, batched.jacobians_from
    batched.forward_kinematics, batched.jacobians_from = _pin_forward, _pin_jacobians
    try:
        yield
    finally:
        batched.forward_kinematics, batched.jacobians_from = saved


def _timed_solve(problem, q0, targets, iters, runs, pin, kwargs):
    """Best CPU seconds of ``runs`` solves and the last result."""
    best = np.inf
    for _ in range(runs):
        with pinocchio_in_solver() if pin else nullcontext():
            start = time.process_time()
            res = batched.solve_batched(problem, q0, targets, max_iters=iters, **kwargs)
            best = min(best, time.process_time() - start)
    return best, res


def solver_table(problems, rng, runs):
    rows = []
    for name, problem in problems.items():
        batch, iters = SOLVES[name]
        q_true = _random_q(problem, rng, batch)
        targets = numpy_kin.forward_points(problem, q_true)
        if name == "contacts":  # from the neutral pose, as benchmarks/contacts.py
            q0 = np.tile(problem.clip(problem.posture_reference), (batch, 1))
            kwargs = {"tol": 1e-3}
        else:  # synthesize starts at the simulated frame, its posture reference (labels.py)
            q0 = problem.clip(q_true + rng.normal(0.0, 0.05, q_true.shape))
            kwargs = {"tol": 5e-4, "posture_reference": q0}

        (t_np, r_np), (t_pin, r_pin) = (
            _timed_solve(problem, q0, targets, iters, runs, pin, kwargs) for pin in (False, True)
        )
        rows.append(
            [
                name,
                batch,
                iters,
                f"{t_np * 1e3:.1f}",
                f"{t_pin * 1e3:.1f}",
                f"{t_np / t_pin:.2f}",
                f"{np.abs(r_np.q - r_pin.q).max():.1e}",
                f"{np.abs(r_np.tip_error - r_pin.tip_error).max():.1e}",
                f"{int((r_np.iterations != r_pin.iterations).sum())}/{batch}",
                f"{int((r_np.converged != r_pin.converged).sum())}/{batch}",
                f"{r_np.converged.mean() * 100:.0f}",
            ]
        )
    print(f"\nPart 2: solve_batched, CPU ms per call (best of {runs}), numpy vs pin kinematics")
    _table(
        [
            "problem",
            "rows",
            "iters",
            "numpy ms",
            "pin ms",
            "np/pin",
            "max |dq|",
            "max |d tip err| [m]",
            "iters differ",
            "converged differ",
            "numpy conv %",
        ],
        rows,
    )


def dynamics_line(rng, budget):
    from stages.ik.hand import hand_scene
    from stages.sim.dynamics import HandDynamics

    scene = hand_scene(HAND)
    dyn = HandDynamics(scene.model, scene.hand.palm_body)
    batch = 64
    q = rng.uniform(-0.2, 1.0, (batch, dyn.nv))
    qd, qdd = rng.normal(size=(batch, dyn.nv)), rng.normal(size=(batch, dyn.nv))
    rot = np.broadcast_to(np.eye(3), (batch, 3, 3))
    us = _cpu_us(lambda: dyn.features(q, qd, qdd, mount_rot=rot), batch, budget)
    print(
        f"\nPart 3: torque features (stages.sim.dynamics, palm-based, {dyn.nv} finger dofs): "
        f"{us:.1f} CPU us per state (batch {batch}; rnea + 2 gravity passes per state)"
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quick", action="store_true", help="shorter timing runs")
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    problems = _problems()
    print(f"hand {HAND}; problems: " + ", ".join(
        f"{k} ({p.n_dof} dofs, {p.n_targets} targets)" for k, p in problems.items()
    ))  # fmt: skip
    kinematics_table(problems, rng, 0.05 if args.quick else 0.2)
    solver_table(problems, rng, 1 if args.quick else 3)
    dynamics_line(rng, 0.05 if args.quick else 0.2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
