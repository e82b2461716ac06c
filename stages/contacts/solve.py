"""IK of sampled contact problems: batched solver or the mink loop, grouped by finger set.

Samples that share a set of contacting fingers share one :class:`stages.ik.IKProblem` (see
:mod:`stages.contacts.hand`), so a chunk is solved as a few batches. Non-contacting fingers are
not optimised (they do not move any target) and keep the sampled joint values.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from stages.contacts.hand import WRIST_POINTS, hand_scene, ik_problem, wrist_pose
from stages.contacts.sampling import Sample
from stages.ik import IKProblem, forward_points, solve_batched, solve_mink

__all__ = ["Solution", "problem_for", "solve_samples", "targets_for"]


class Solution(NamedTuple):
    """IK results of a batch of samples.

    Attributes:
        wrist: wrist joint values.  # (B, 6)
        q: finger joints, spec.finger_joints order [rad].  # (B, J)
        residual: largest pad-centre distance to its target over contacting fingers [m].  # (B,)
        iterations: solver iterations.  # (B,)
    """

    wrist: np.ndarray
    q: np.ndarray
    residual: np.ndarray
    iterations: np.ndarray


def problem_for(cfg, contact: np.ndarray) -> IKProblem:
    """The cached IK problem of one contact set."""
    fingers = tuple(int(i) for i in np.flatnonzero(contact))
    return ik_problem(
        cfg.hand,
        fingers,
        float(cfg.align_depth),
        float(cfg.align_weight),
        float(cfg.wrist_weight),
        float(cfg.finger_posture_weight),
    )


def targets_for(cfg, samples: Sequence[Sample]) -> np.ndarray:
    """World targets of the problem's points for samples sharing a contact set.  # (B, T, 3)"""
    scene = hand_scene(cfg.hand)
    rot, pos = wrist_pose(scene, np.stack([s.wrist for s in samples]))
    out = []
    for b, s in enumerate(samples):
        rows = []
        for i in np.flatnonzero(s.contact):
            rows.append(s.target[i])
            rows.append(s.target[i] + cfg.align_depth * s.normal[i])
        rows.extend(pos[b] + WRIST_POINTS @ rot[b].T)
        out.append(rows)
    return np.asarray(out, dtype=np.float64)


def solve_samples(cfg, samples: Sequence[Sample], solver: str | None = None) -> Solution:
    """Solve every sample's IK.

    Args:
        cfg: the contacts config (solver, iterations, tolerance, weights).
        samples: sampled problems.
        solver: "batched" or "mink"; default ``cfg.solver``.

    Returns:
        Per-sample solution in the order of ``samples``.
    """
    solver = solver or cfg.solver
    scene = hand_scene(cfg.hand)
    spec = scene.hand
    n = len(samples)
    wrist = np.stack([s.wrist for s in samples]) if n else np.zeros((0, 6))
    q = np.stack([s.q for s in samples]).copy() if n else np.zeros((0, len(spec.finger_joints)))
    residual, iterations = np.zeros(n), np.zeros(n, dtype=np.int32)
    groups: dict[tuple[bool, ...], list[int]] = {}
    for b, s in enumerate(samples):
        groups.setdefault(tuple(bool(c) for c in s.contact), []).append(b)
    for key in sorted(groups):
        idx = groups[key]
        contact = np.array(key)
        problem = problem_for(cfg, contact)
        cols = np.concatenate(
            [spec.finger_joint_indices(spec.fingers[i].name) for i in np.flatnonzero(contact)]
        )
        q0 = np.concatenate([wrist[idx], q[idx][:, cols]], axis=1)
        targets = targets_for(cfg, [samples[b] for b in idx])
        if solver == "batched":
            res = solve_batched(problem, q0, targets, max_iters=cfg.max_iters, tol=cfg.ik_tol)
            sol_q, its = res.q, res.iterations
        else:
            runs = [
                solve_mink(problem, q0[j], targets[j], max_iters=cfg.max_iters, tol=cfg.ik_tol)
                for j in range(len(idx))
            ]
            sol_q = np.stack([r.q for r in runs])
            its = np.array([int(r.iterations) for r in runs])
        pts = forward_points(problem, sol_q)
        n_pad = 2 * int(contact.sum())
        err = np.linalg.norm(pts[:, 0:n_pad:2] - targets[:, 0:n_pad:2], axis=-1)
        wrist[idx] = sol_q[:, :6]
        sub = q[idx]
        sub[:, cols] = sol_q[:, 6:]
        q[idx] = sub
        residual[idx] = err.max(axis=1)
        iterations[idx] = its
    return Solution(wrist=wrist, q=q, residual=residual, iterations=iterations)
