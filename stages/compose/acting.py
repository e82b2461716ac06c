"""Acting in the composite environments (issue 28): the residuals' bounds, which dimensions a
residual owns, and the concurrent stage's action synthesis, shared by the runtime
(:mod:`stages.compose.runtime`), the Task-B residual environments
(:mod:`stages.compose.task_b_env`) and the composite evaluation.

API: :class:`ResidualBounds` (β of the stabilizer, per joint, and of the Task-B residual, per
dimension kind), :func:`residual_dims` / :func:`stabilizer_joints` (what a residual trained
with a finger mask acts on), :func:`compose_actions` (one step's synthesized actions for
a row's switches), :func:`composite_success` (S_A·S_B), :func:`stabilize` (a batch of
stabilizer residuals from its observations), :func:`window` (a policy's observation history),
:func:`check_dims` (a residual's size against its mask).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from stages.compose.residual_envs import beta_vector
from stages.compose.synthesis import (
    Method,
    blend,
    residual_command,
    stabilizer_command,
    synthesize,
)
from stages.compose.terms import phase, stabilizer_obs, task_b_residual_obs
from stages.compose.vec_env import CompositeVecEnv
from stages.primitives.reader import SkillError
from stages.release.reader import expand_mask, parse_mask

__all__ = [
    "CONTACT_FORCE",
    "stabilizer_command",
    "ResidualBounds",
    "check_dims",
    "compose_actions",
    "composite_success",
    "concurrent_actions",
    "residual_dims",
    "stabilize",
    "stabilizer_joints",
    "transition_actions",
    "window",
]

CONTACT_FORCE = 0.05
"""A finger touches the object above this normal force [N] (the held states' threshold)."""


@dataclass(frozen=True)
class ResidualBounds:
    """The residuals' per-dimension bounds.

    Attributes:
        stabilizer: β of the preserved joints [rad]: one number for every joint, or a
            mapping joint name -> β with a ``"default"`` (as
            :func:`~stages.compose.residual_envs.beta_vector` reads it).
        wrist_translation: β of the Task-B residual on the wrist slides [m].
        wrist_rotation: β on the wrist rotations [rad].
        fingers: β on the finger joints [rad].
        fingers_full: β of the FullRes. residual on the finger joints [rad] (wider: with no
            masks it must undo the frozen Task-B action on the holding fingers).
    """

    stabilizer: float | Mapping[str, float] = 0.15
    wrist_translation: float = 0.02
    wrist_rotation: float = 0.1
    fingers: float = 0.2
    fingers_full: float = 1.0

    def stabilizer_beta(self, pool: CompositeVecEnv, joints: np.ndarray) -> np.ndarray:
        """β of finger joints ``joints`` (indices into the hand's finger joints).  # (P,)"""
        names = list(pool.cs.scene.hand.finger_joints)
        return beta_vector(self.stabilizer, [names[j] for j in joints])

    def task_b(self, dims: np.ndarray, n_action: int, full_res: bool = False) -> np.ndarray:
        """β over the whole action, 0 outside ``dims`` (the residual's dimensions);
        ``full_res``: the FullRes. residual's finger bound."""
        full = np.full(n_action, self.fingers_full if full_res else self.fingers)
        full[:3], full[3:6] = self.wrist_translation, self.wrist_rotation
        out = np.zeros(n_action)
        out[dims] = full[dims]
        return out


def composite_success(retained_throughout: bool, task_b_success: bool) -> bool:
    """S_A · S_B: Task B done with Task A's outcome kept throughout (neither alone counts)."""
    return bool(retained_throughout) and bool(task_b_success)


def residual_dims(pool: CompositeVecEnv, kind: str, mask: str | None = None) -> np.ndarray:
    """The action dimensions a Task-B residual of ``kind`` ("masked"/"full") trained with
    finger mask ``mask`` (None: the row's) acts on: the wrist and the released joints, or all."""
    if kind != "masked":
        return np.arange(len(pool.m_b))
    if mask is None or mask == pool.finger_mask:
        return np.flatnonzero(pool.m_b)
    hand = pool.cs.scene.hand
    return np.flatnonzero(expand_mask(hand, parse_mask(mask, len(hand.fingers))).task_b)


def stabilizer_joints(pool: CompositeVecEnv, mask: str | None = None) -> np.ndarray:
    """The finger-joint indices a stabilizer trained with finger mask ``mask`` (None: the
    row's) acts on: that mask's preserved joints."""
    if mask is None or mask == pool.finger_mask:
        return pool.preserved
    hand = pool.cs.scene.hand
    return np.flatnonzero(expand_mask(hand, parse_mask(mask, len(hand.fingers))).task_a[6:])


def compose_actions(
    pool: CompositeVecEnv,
    rows: Sequence[int],
    method: Method,
    a_b: np.ndarray,
    u_b: np.ndarray | None,
    u_a: np.ndarray | None,
    bounds: ResidualBounds,
    a_joints: np.ndarray | None = None,
    b_dims: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The concurrent stage's actions and the base actions the stabilizer observes.

    A stabilizer trained on other preserved joints than the row's (a Task-A skill's stabilizer
    on the union of its pairs' masks; −Finger's 11111) corrects only the joints the row
    preserves too; the row's other preserved joints hold ``q_hold``. A masked Task-B residual
    trained on other dimensions corrects only those the row gives Task B (−Finger: the wrist).

    Args:
        pool: the environments.
        rows: environment indices.
        method: the row's switches.
        a_b: the frozen Task-B actions.  # (R, n_action)
        u_b: the Task-B residuals on ``b_dims`` (None: no residual).  # (R, D)
        u_a: the stabilizer's residuals on ``a_joints`` (None: q_hold).  # (R, P)
        bounds: the β's.
        a_joints: finger-joint indices ``u_a`` refers to (None: the row's preserved joints,
            :func:`stabilizer_joints`).
        b_dims: action dimensions ``u_b`` refers to (None: :func:`residual_dims` of the row).

    Returns:
        (actions, base): the synthesized actions and, per row, the Task-B side with the
        preserved joints at q_hold (the stabilizer's "executed base action").
    """
    n_action = len(pool.m_a)
    b = np.asarray(a_b, dtype=np.float64).copy()
    if u_b is not None:
        dims = residual_dims(pool, method.b_residual) if b_dims is None else np.asarray(b_dims)
        beta = bounds.task_b(dims, n_action, full_res=method.b_residual == "full")
        if method.b_residual == "masked":
            beta[~pool.m_b] = 0.0  # never on a dimension the row gives Task A
        full_u = np.zeros_like(b)
        full_u[:, dims] = u_b
        b = residual_command(b, full_u, beta)
    joints = pool.preserved if a_joints is None else np.asarray(a_joints)
    keep = np.isin(joints, pool.preserved)  # the stabilizer's joints the row preserves
    pres = 6 + joints[keep]
    beta_a = bounds.stabilizer_beta(pool, joints[keep])
    out, base = np.empty_like(b), np.empty_like(b)
    for k, i in enumerate(rows):
        a_a = pool.q_hold[i].copy()
        if u_a is not None and len(pres):
            a_a[pres] = stabilizer_command(
                pool.q_hold[i, pres], np.asarray(u_a[k])[keep], beta_a, pool.lo[pres], pool.hi[pres]
            )
        base[k] = synthesize(pool.q_hold[i], b[k], pool.m_a, pool.m_b)
        if method.masked == "mask":
            a_a[:6] = 0.0  # Task A commands no wrist motion (the mask gives the wrist to B)
            out[k] = synthesize(a_a, b[k], pool.m_a, pool.m_b)
        elif method.masked == "blend":
            out[k] = blend(a_a, b[k])
        else:
            out[k] = b[k]
    return out, base


def check_dims(
    m: Method,
    pool: CompositeVecEnv,
    stabilizer,
    b_residual,
    n_joints: int | None = None,
    n_dims: int | None = None,
) -> None:
    """The residual policies must act on as many joints/dimensions as the masks they were
    trained with give them (``stabilizer_mask``/``residual_mask``; None: the row's)."""
    if n_joints is None:
        n_joints = len(pool.preserved)
    if n_dims is None:
        n_dims = len(residual_dims(pool, m.b_residual or "masked"))
    if m.stabilizer and stabilizer.act_dim != n_joints:
        raise SkillError(
            f"method {m.name}: the stabilizer acts on {stabilizer.act_dim} joints, its mask "
            f"preserves {n_joints} (pass the mask it was trained with as stabilizer_mask)"
        )
    if m.b_residual and b_residual.act_dim != n_dims:
        raise SkillError(
            f"method {m.name}: the Task-B residual acts on {b_residual.act_dim} dimensions, "
            f"its mask gives it {n_dims} ({m.b_residual}; pass residual_mask)"
        )


def window(history: list, size: int) -> np.ndarray:
    """The last ``size`` observations, the first repeated until there are enough."""
    window = history[-size:]
    if len(window) < size:
        window = [window[0]] * (size - len(window)) + window
    return np.asarray(window)


def stabilize(policy, pool, rows, prev_u, base, in_transition: bool, joints=None):
    """The stabilizer's residuals for ``rows`` (None without a stabilizer)."""
    if policy is None:
        return None
    obs = np.stack(
        [
            stabilizer_obs(
                pool.cs,
                pool.datas[i],
                pool.preserved if joints is None else joints,
                prev_u[i],
                base[i],
                phase(in_transition, _since_held(pool, i)),
                CONTACT_FORCE,
            )
            for i in rows
        ]
    )
    return np.asarray(policy.act(obs.astype(np.float32)), dtype=np.float64)


def _since_held(pool: CompositeVecEnv, i: int) -> float:
    return float(pool.datas[i].time - pool.held_time[i])


def transition_actions(pool, rows, fractions, m, stabilizer, prev_u, base, bounds, joints):
    """One transition step's actions for ``rows`` (row ``k`` ``fractions[k]`` of the way): the
    transition motion, the preserved joints at ``q_hold`` plus the row's stabilizer (``m``'s
    switch). Updates ``base`` (what the stabilizer sees next) and ``prev_u`` in place.
    # (len(rows), n_action)"""
    u_a = stabilize(stabilizer if m.stabilizer else None, pool, rows, prev_u, base, True, joints)
    acts = np.stack(
        [
            pool.transition_action(i, f, m.masked != "none")
            for i, f in zip(rows, fractions, strict=True)
        ]
    )
    base[rows] = acts
    if u_a is not None:
        keep = np.isin(joints, pool.preserved)
        pres = 6 + joints[keep]
        beta = bounds.stabilizer_beta(pool, joints[keep])
        for k, i in enumerate(rows):
            acts[k, pres] = stabilizer_command(
                pool.q_hold[i, pres], u_a[k][keep], beta, pool.lo[pres], pool.hi[pres]
            )
        prev_u[rows] = np.clip(np.nan_to_num(u_a), -1, 1)
    return acts


def concurrent_actions(pool, rows, m, a_b, policies, state, bounds, a_joints, b_dims):
    """One concurrent step's actions for ``rows``: the row's stabilizer and Task-B residual
    (``policies`` = (stabilizer, b_residual), used per ``m``'s switches) around the frozen
    Task-B actions ``a_b``, synthesized by :func:`compose_actions`. ``state`` = (previous
    stabilizer residuals, previous Task-B residuals, the base actions), updated in place.
    # (len(rows), n_action)"""
    stabilizer, b_residual = policies
    prev_ua, prev_ub, base = state
    u_a = stabilize(
        stabilizer if m.stabilizer else None, pool, rows, prev_ua, base, False, a_joints
    )
    u_b = None
    if m.b_residual:
        obs = np.stack(
            [
                task_b_residual_obs(
                    pool.cs, pool.datas[i], pool.held_pos[i], prev_ub[i], a_b[k], CONTACT_FORCE
                )
                for k, i in enumerate(rows)
            ]
        )
        u_b = np.clip(np.nan_to_num(b_residual.act(obs.astype(np.float32))), -1, 1)
        prev_ub[rows] = u_b
    acts, base_rows = compose_actions(pool, rows, m, a_b, u_b, u_a, bounds, a_joints, b_dims)
    base[rows] = base_rows
    if u_a is not None:
        prev_ua[rows] = np.clip(np.nan_to_num(u_a), -1, 1)
    return acts
