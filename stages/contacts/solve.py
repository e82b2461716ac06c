"""IK of sampled contact problems: the batched solver or the mink loop, on the same objective.

Per sample the objective has a pad-centre and an alignment target per contacting finger (see
:mod:`stages.ik.hand`) and a posture regulariser: wrist toward the sample's sampled wrist,
contacting finger joints toward neutral. Only the pad targets decide convergence. Non-contacting
fingers are not optimised and keep their sampled joint values.

- ``batched``: one batch for every sample of a chunk, on the all-finger problem: a sample's
  non-contacting fingers get target weight 0 and frozen joints (``dof_mask``), which is exactly
  its own finger set's objective, so rows stay independent while the batch stays large.
- ``mink``: one solve per sample on the problem of its own finger set (the reference loop).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from stages.contacts.sample import Sample
from stages.ik import IKProblem, solve_batched, solve_mink
from stages.ik.hand import hand_scene, ik_problem

_STALL = (1e-2, 5)  # (stall_rel, stall_window) of every solve but the grasp sampler's fits

__all__ = ["Solution", "problem_for", "solve_grasp_fits", "solve_samples", "targets_for"]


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
    """The cached IK problem of one contact set (all True: the batched all-finger problem)."""
    fingers = tuple(int(i) for i in np.flatnonzero(contact))
    return ik_problem(
        cfg.hand,
        fingers,
        float(cfg.align_depth),
        float(cfg.align_weight),
        float(cfg.wrist_weight),
        float(cfg.wrist_rot_weight),
        float(cfg.finger_posture_weight),
        float(cfg.thumb_posture_weight),
    )


def targets_for(cfg, sample: Sample, fingers: np.ndarray) -> np.ndarray:
    """World targets (pad centre, alignment point) of ``fingers``' problem points.  # (2F', 3)"""
    rows = []
    for i in fingers:
        rows.append(sample.target[i])
        rows.append(sample.target[i] + cfg.align_depth * sample.normal[i])
    return np.asarray(rows, dtype=np.float64).reshape(-1, 3)


def _dof_columns(spec, fingers, model) -> np.ndarray:
    """Finger-joint columns (spec.finger_joints order) of the fingers, problem dof order (the
    model's joint order, which need not be the spec's finger order: a thumb listed first)."""
    cols = np.concatenate([spec.finger_joint_indices(spec.fingers[i].name) for i in fingers])
    adr = [model.jnt_qposadr[model.joint(spec.finger_joints[c]).id] for c in cols]
    return cols[np.argsort(adr, kind="stable")]


def solve_samples(
    cfg, samples: Sequence[Sample], solver: str | None = None, stall: tuple[float, int] = _STALL
) -> Solution:
    """Solve every sample's IK.

    Args:
        cfg: the contacts config (solver, iterations, tolerance, weights).
        samples: sampled problems.
        solver: "batched" or "mink"; default ``cfg.solver``.
        stall: the batched solver's (stall_rel, stall_window) (the mink loop has its own).

    Returns:
        Per-sample solution in the order of ``samples``.
    """
    solver = solver or cfg.solver
    spec = hand_scene(cfg.hand).hand
    n = len(samples)
    wrist = np.stack([s.wrist for s in samples]) if n else np.zeros((0, 6))
    q = np.stack([s.q for s in samples]).copy() if n else np.zeros((0, len(spec.finger_joints)))
    residual, iterations = np.zeros(n), np.zeros(n, dtype=np.int32)
    if n == 0:
        return Solution(wrist, q, residual, iterations)
    if solver == "batched":
        _solve_batched(cfg, spec, samples, wrist, q, residual, iterations, stall)
        return Solution(wrist, q, residual, iterations)
    for b, s in enumerate(samples):
        fingers = np.flatnonzero(s.contact)
        problem = problem_for(cfg, s.contact)
        cols = _dof_columns(spec, fingers, problem.model)
        q0 = np.concatenate([wrist[b], q[b, cols]])
        ref = problem.posture_reference.copy()
        ref[:6] = wrist[b]
        targets = targets_for(cfg, s, fingers)
        pad = np.arange(len(targets)) % 2 == 0
        res = solve_mink(
            problem,
            q0,
            targets,
            max_iters=cfg.max_iters,
            tol=cfg.ik_tol,
            posture_reference=ref,
            converge_mask=pad,
        )
        wrist[b], q[b, cols] = res.q[:6], res.q[6:]
        residual[b] = res.tip_error[pad].max()
        iterations[b] = int(res.iterations)
    return Solution(wrist, q, residual, iterations)


def _solve_batched(cfg, spec, samples, wrist, q, residual, iterations, stall) -> None:
    """The batched branch of :func:`solve_samples` (fills its arrays in place)."""
    n, n_f = len(samples), len(spec.fingers)
    every = np.arange(n_f)
    problem = problem_for(cfg, np.ones(n_f, dtype=bool))
    cols = _dof_columns(spec, every, problem.model)
    contact = np.stack([s.contact for s in samples])  # (B, F)
    q0 = np.concatenate([wrist, q[:, cols]], axis=1)
    ref = np.tile(problem.posture_reference, (n, 1))
    ref[:, :6] = wrist
    targets = np.stack([targets_for(cfg, s, every) for s in samples])  # (B, 2F, 3)
    weights = np.tile(problem.target_weights, (n, 1)) * np.repeat(contact, 2, axis=1)
    finger_of_col = np.concatenate([np.full(len(spec.fingers[i].joints), i) for i in every])[
        cols
    ]  # finger of each finger dof, problem order
    dof_mask = np.concatenate([np.ones((n, 6), bool), contact[:, finger_of_col]], axis=1)
    pad = np.arange(2 * n_f) % 2 == 0
    res = solve_batched(
        problem,
        q0,
        targets,
        max_iters=cfg.max_iters,
        tol=cfg.ik_tol,
        posture_reference=ref,
        target_weights=weights,
        dof_mask=dof_mask,
        converge_mask=pad & (weights > 0),
        stall_rel=stall[0],
        stall_window=stall[1],
    )
    wrist[:] = res.q[:, :6]
    q[:, cols] = res.q[:, 6:]
    err = np.where(contact, res.tip_error[:, pad], 0.0)
    residual[:] = err.max(axis=1)
    iterations[:] = res.iterations


def solve_grasp_fits(cfg, draws: Sequence[Sample], held: np.ndarray) -> Solution:
    """Solve grasp-mode fits: those with ``held`` set with the thumb held near neutral
    (``grasp_thumb_posture_weight``), the others with ``thumb_posture_weight``. The sampler
    holds the thumb only in fits around round objects: a pinch's thumb closes onto the index
    and middle finger across a thin object, far from its neutral pose, and on a flat face a
    held thumb collides with the fingers. Rows are independent, so splitting the batch
    changes no result. Their IK stops stalling fits sooner (``fit_stall_rel`` over
    ``fit_stall_window`` iterations): most fits stall short of their targets, and the
    sampler's filters, not the fit's residual, decide what a fit is worth."""
    grasp_cfg = cfg.for_mode("grasp")
    held_cfg = dataclasses.replace(grasp_cfg, thumb_posture_weight=cfg.grasp_thumb_posture_weight)
    stall = (cfg.fit_stall_rel, cfg.fit_stall_window)
    parts = []
    for flag, mode_cfg in ((True, held_cfg), (False, grasp_cfg)):
        rows = np.flatnonzero(held == flag)
        if len(rows):
            fits = [draws[k] for k in rows]
            parts.append((rows, solve_samples(mode_cfg, fits, stall=stall)))
    out = [np.zeros((len(draws),) + f.shape[1:], f.dtype) for f in parts[0][1]]
    for rows, sol in parts:
        for field, part in zip(out, sol, strict=True):
            field[rows] = part
    return Solution(*out)
