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

__all__ = ["SHIFT", "finger_models"]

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
