"""One sampled contact problem (what the samplers draw and the IK solves)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["Sample"]


class Sample(NamedTuple):
    """One sampled contact problem.

    Attributes:
        wrist: sampled wrist joint values (start and regulariser reference).  # (6,)
        q: finger joints at the start, spec.finger_joints order [rad].  # (J,)
        contact: which fingers must touch.  # (F,)
        target: pad-centre target per finger, world [m] (unused where not contacting).  # (F, 3)
        normal: outward surface normal at the target, world.  # (F, 3)
    """

    wrist: np.ndarray
    q: np.ndarray
    contact: np.ndarray
    target: np.ndarray
    normal: np.ndarray
