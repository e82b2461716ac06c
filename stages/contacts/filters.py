"""Collision filters that keep one finger's contact pairs (fast first-touch queries).

MuJoCo collides a geom pair when ``contype1 & conaffinity2 or contype2 & conaffinity1`` (after
its parent-child and exclude filters, which are left as they are). With the finger's contype and
every other geom's conaffinity moved :data:`SHIFT` bits up, a pair of two other geoms never
collides, a pair of the finger with another geom exactly as before, and two of the finger's own
geoms never (:meth:`stages.contacts.acceptance.Acceptor.first_touch` ignores those). The narrow
phase of the kept pairs is unchanged, so ``mj_collision`` on such a model finds bit for bit the
full model's contacts of the finger (tests/stages/contacts/test_fast_queries.py) at a fraction
of the cost.
"""

from __future__ import annotations

import copy

import mujoco
import numpy as np

__all__ = ["SHIFT", "FingerCloser", "finger_models"]

SHIFT = 16
"""Bits the masks are moved by (the scene's masks must fit below them)."""


def finger_models(
    model: mujoco.MjModel, geom_finger: np.ndarray, n_fingers: int
) -> list[mujoco.MjModel] | None:
    """One filtered copy of ``model`` per finger (see the module docstring).

    Args:
        model: the scene model.
        geom_finger: finger index of every geom, -1 for none.  # (ngeom,)
        n_fingers: number of fingers.

    Returns:
        The models in finger order, or None where a mask uses bit :data:`SHIFT` or above.
    """
    ct = model.geom_contype.astype(np.int64)
    ca = model.geom_conaffinity.astype(np.int64)
    if max(ct.max(), ca.max()) >= 1 << SHIFT:
        return None
    out = []
    for f in range(n_fingers):
        mine = geom_finger == f
        mf = copy.copy(model)
        mf.geom_contype[:] = np.where(mine, ct << SHIFT, ct)
        mf.geom_conaffinity[:] = np.where(mine, ca, ca << SHIFT)
        for b in range(model.nbody):  # the bodies' filter: the OR of their geoms'
            geoms = model.geom_bodyid == b
            mf.body_contype[b] = np.bitwise_or.reduce(mf.geom_contype[geoms], initial=0)
            mf.body_conaffinity[b] = np.bitwise_or.reduce(mf.geom_conaffinity[geoms], initial=0)
        out.append(mf)
    return out


class FingerCloser:
    """:meth:`stages.contacts.acceptance.Acceptor.first_touch` on the per-finger models, with
    the per-query work cut to what changes along a curl (the same results, bit for bit:
    tests/stages/contacts/test_fast_queries.py).

    A closure sets the configuration once and then writes only the closing finger's joints
    per query (the other joints are the same in every query of a closure); the masks of the
    finger's geoms are built once per acceptor, not per query; a query's few contacts are
    classified in a plain loop (a dozen NumPy calls per query cost more than the collision
    detection). The grid and the bisection are the acceptor's.

    Args:
        acceptor: an :class:`~stages.contacts.acceptance.Acceptor` whose per-finger models
            exist (``acceptor._finger_scenes`` is not None) and that is not the reference.
    """

    def __init__(self, acceptor) -> None:
        scenes = acceptor._finger_scenes
        if scenes is None or acceptor.reference:
            raise ValueError("FingerCloser needs the per-finger models of a fast acceptor")
        sc = acceptor.scene
        spec = sc.hand
        hand, obj, _, _, tips = acceptor._geoms
        self._scenes = scenes
        self._rest = acceptor._rest_qpos
        self._wrist_adr, self._finger_adr = sc.wrist_qpos_adr, sc.finger_qpos_adr
        self._hand, self._obj = hand.tolist(), obj.tolist()
        self._fingers = []
        for f, finger in enumerate(spec.fingers):
            idx = spec.finger_joint_indices(finger.name)
            tip = np.zeros(len(hand), dtype=bool)
            tip[tips[f]] = True
            mine = acceptor._geom_finger == f
            self._fingers.append((idx, self._finger_adr[idx], mine.tolist(), tip.tolist()))
        self._grids: dict[int, list[float]] = {}

    def _grid(self, steps: int) -> list[float]:
        if steps not in self._grids:
            self._grids[steps] = [float(t) for t in np.linspace(0.0, 1.0, steps + 1)[1:]]
        return self._grids[steps]

    def first_touch(
        self, wrist: np.ndarray, q: np.ndarray, finger: int, closed: np.ndarray, steps: int = 24
    ) -> tuple[float, bool]:
        """As :meth:`stages.contacts.acceptance.Acceptor.first_touch` (same arguments, same
        result)."""
        m, d = self._scenes[finger]
        idx, adr, mine, tip = self._fingers[finger]
        obj, hand = self._obj, self._hand
        d.qpos[:] = self._rest
        d.qpos[self._wrist_adr] = wrist
        d.qpos[self._finger_adr] = q
        start, delta = q[idx], closed[idx] - q[idx]

        def touch(t: float) -> int:
            """0: clear; 1: the tip body touches the object; 2: blocked (the acceptor's)."""
            d.qpos[adr] = start + t * delta
            mujoco.mj_kinematics(m, d)
            mujoco.mj_collision(m, d)
            n = d.ncon
            if n == 0:
                return 0
            contact = d.contact
            on_obj = False
            for (g1, g2), dist in zip(
                contact.geom[:n].tolist(), contact.dist[:n].tolist(), strict=True
            ):
                if not dist < 0:
                    continue
                m1, m2 = mine[g1], mine[g2]
                if not (m1 or m2):
                    continue
                own, other = (g1, g2) if m1 else (g2, g1)
                if obj[other]:
                    if not tip[own]:
                        return 2  # another link of the finger touches the object
                    on_obj = True
                elif not (m1 and m2) and (not hand[other] or dist < -1e-5):
                    return 2  # the table, or another finger/the palm pressed in
            return 1 if on_obj else 0

        lo = 0.0
        for t in self._grid(steps):
            hit = touch(t)
            if hit:
                hi = t
                for _ in range(4):
                    mid = 0.5 * (lo + hi)
                    if touch(mid):
                        hi = mid
                    else:
                        lo = mid
                return lo, hit == 1 and touch(hi) == 1
            lo = t
        return 1.0, False
