"""Collision repair: the penetration penalties of the contact optimisation, in MuJoCo.

The IK solvers (:mod:`stages.ik`) know tip targets, limits and a regulariser but no geometry.
This second phase adds the penalties for geoms penetrating the object, the table or each other:
a few damped Gauss-Newton steps over every hand dof (wrist and all fingers) of

    sum_c  w_p^2 * min(0, dist_c - margin_c)^2  +  sum_f |p_f - x_f|^2 + w_a^2 |a_f - y_f|^2

where ``dist_c`` is the signed distance of a MuJoCo contact (row ``n_c^T (J_2 - J_1)`` from
``mj_jac`` at the contact point), the margin is ``-pad_depth / 2`` for a contacting pad on the
object and ``+0.2 mm`` for everything else, and the pad / alignment targets are those of the IK.
Steps stop once no contact is below its margin *and* every contacting pad is within 1 mm of its
target: a step that clears a penetration can overshoot (it is a linearisation), so the pads are
pulled back onto their targets afterwards instead of being left off the surface.
"""

from __future__ import annotations

import mujoco
import numpy as np

from stages.contacts.acceptance import Acceptor

__all__ = ["repair"]

_PENALTY_WEIGHT = 3.0
_DAMPING = 1e-5
_CLEAR = 2e-4  # [m]
_PAD_SETTLED = 1e-3  # [m] pads this close to their targets need no more steps


def _point_jac(m, d, body: int, point: np.ndarray, dofs: np.ndarray) -> np.ndarray:
    jac = np.zeros((3, m.nv))
    if body > 0:
        mujoco.mj_jac(m, d, jac, None, point, body)
    return jac[:, dofs]


def repair(
    acceptor: Acceptor,
    cfg,
    wrist: np.ndarray,
    q: np.ndarray,
    contact: np.ndarray,
    target: np.ndarray,
    normal: np.ndarray,
    max_step: float | None = None,
    iters: int | None = None,
) -> tuple[np.ndarray, np.ndarray, int]:
    """Push a configuration out of collisions while keeping its pads on their targets.

    Args:
        acceptor: the object scene's checker (its data is used as scratch).
        cfg: the contacts config (``repair_iters``, ``pad_depth``, alignment settings).
        wrist: wrist joint values.  # (6,)
        q: finger joints [rad].  # (J,)
        contact: contacting fingers.  # (F,)
        target: pad targets, world [m].  # (F, 3)
        normal: outward normals at the targets, world.  # (F, 3)
        max_step: largest change of any dof per step [m or rad] (a trust region: without it
            a step on a badly conditioned contact row can throw the hand far off); None: no
            limit (push mode).
        iters: most steps; default ``cfg.repair_iters``.

    Returns:
        Repaired wrist, finger joints and the number of steps taken.
    """
    sc, m = acceptor.scene, acceptor.model
    pads = acceptor._geoms[3]
    dofs = np.concatenate([sc.wrist_dof_adr, sc.finger_dof_adr])
    jids = np.array([m.dof_jntid[i] for i in dofs])
    lo = np.where(m.jnt_limited[jids], m.jnt_range[jids, 0], -np.inf)
    hi = np.where(m.jnt_limited[jids], m.jnt_range[jids, 1], np.inf)
    x = np.concatenate([wrist, q]).astype(np.float64)
    allowed = set(pads[contact].tolist())
    steps = 0
    for _ in range(cfg.repair_iters if iters is None else iters):
        d = acceptor.set(x[:6], x[6:])
        rows, res, wts = _penetration_rows(acceptor, cfg, d, allowed, dofs)
        pad_error = 0.0
        for f in np.flatnonzero(contact):
            site = int(sc.pad_site_ids[f])
            pad_error = max(pad_error, float(np.linalg.norm(d.site_xpos[site] - target[f])))
        if not rows and pad_error < _PAD_SETTLED:
            break
        _add_pad_rows(acceptor, cfg, d, (contact, target, normal), dofs, (rows, res, wts))
        jac, r, w2 = np.asarray(rows), np.asarray(res), np.asarray(wts) ** 2
        h = jac.T @ (w2[:, None] * jac) + _DAMPING * np.eye(len(dofs))
        dx = np.linalg.solve(h, jac.T @ (w2 * r))
        if max_step is not None:
            dx *= min(1.0, max_step / max(float(np.abs(dx).max()), 1e-12))
        x = np.clip(x + dx, lo, hi)
        steps += 1
    return x[:6], x[6:], steps


def _penetration_rows(
    acceptor: Acceptor, cfg, d: mujoco.MjData, allowed: set[int], dofs: np.ndarray
) -> tuple[list, list, list]:
    """Jacobian rows, residuals [m] and weights of the hand contacts below their margins:
    ``-pad_depth / 2`` for an ``allowed`` (contacting) pad geom on the object, ``_CLEAR``
    for every other hand contact."""
    m = acceptor.model
    hand, obj = acceptor._geoms[0], acceptor._geoms[1]
    rows, res, wts = [], [], []
    n_con = d.ncon
    if n_con == 0:
        return rows, res, wts
    con = d.contact
    geom, dist = con.geom[:n_con], con.dist[:n_con]
    frame, pos = con.frame[:n_con], con.pos[:n_con]
    # the contact arrays read once (a view per contact costs more than its classification)
    for i, ((g1, g2), dist_i) in enumerate(zip(geom.tolist(), dist.tolist(), strict=True)):
        if not (hand[g1] or hand[g2]):
            continue
        mine = g1 if hand[g1] else g2
        other = g2 if hand[g1] else g1
        margin = -cfg.pad_depth / 2 if (mine in allowed and obj[other]) else _CLEAR
        if dist_i >= margin:
            continue
        j1 = _point_jac(m, d, int(m.geom_bodyid[g1]), pos[i], dofs)
        j2 = _point_jac(m, d, int(m.geom_bodyid[g2]), pos[i], dofs)
        rows.append(frame[i, :3] @ (j2 - j1))
        res.append(margin - dist[i])
        wts.append(_PENALTY_WEIGHT)
    return rows, res, wts


def _add_pad_rows(acceptor: Acceptor, cfg, d: mujoco.MjData, pads, dofs, system) -> None:
    """Appends to ``system`` (rows, residuals, weights) the rows that pull every contacting
    pad onto its target and a point behind it onto the target's normal line (alignment);
    ``pads`` is (contacting fingers (F,), targets (F, 3), normals (F, 3))."""
    sc, m = acceptor.scene, acceptor.model
    contact, target, normal = pads
    rows, res, wts = system
    for f in np.flatnonzero(contact):
        site = int(sc.pad_site_ids[f])
        body = int(m.site_bodyid[site])
        pos, z = d.site_xpos[site], d.site_xmat[site].reshape(3, 3)[:, 2]
        behind = pos - cfg.align_depth * z
        for point, goal, w in (
            (pos, target[f], 1.0),
            (behind, target[f] + cfg.align_depth * normal[f], cfg.align_weight),
        ):
            jac = _point_jac(m, d, body, point, dofs)
            rows.extend(jac)
            res.extend(goal - point)
            wts.extend([w] * 3)
