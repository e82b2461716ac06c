"""One sample of any mode: the push sampler (:mod:`stages.contacts.sampling`) or the grasp
sampler (:mod:`stages.contacts.grasp_sampler`, which uses the push sampler's start poses and
the IK of :mod:`stages.contacts.solve`); above both, so that neither imports the other's user.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from stages.contacts.acceptance import Acceptor
from stages.contacts.config import GRASP_MODES
from stages.contacts.grasp_sampler import sample_grasps
from stages.contacts.sample import Sample
from stages.contacts.sampling import sample_push
from stages.sim.scene import Scene
from stages.sim.surface import ObjectSurface

__all__ = ["sample_targets"]


def sample_targets(
    cfg,
    mode: str,
    scene: Scene,
    surface: ObjectSurface,
    rng: np.random.Generator,
    blocked: Callable[[np.ndarray, np.ndarray], bool] | None = None,
    tries: int | None = None,
    acceptor=None,
) -> Sample:
    """Draw one sample (see :mod:`stages.contacts.sampling`).

    Args:
        cfg: the contacts config.
        mode: "push", "grasp" or "hold" (the grasp sampler with the hold mode's parameters:
            :meth:`~stages.contacts.config.ContactsConfig.sampling`).
        scene: the object scene (object at rest; defines the object frame).
        surface: surface queries of the object.
        rng: the sample's generator.
        blocked: ``blocked(wrist, q)`` is True for a start pose that is plainly infeasible
            (the hand in the table or deep in the object); such wrist poses are redrawn.
        tries: most wrist poses drawn before the last one is kept anyway (default: 16 for a
            push, ``cfg.tries(mode)`` for the grasp modes, as the stage draws them).
        acceptor: the object scene's :class:`stages.contacts.acceptance.Acceptor` (grasp mode
            closes the fingers with its collision queries); built here if None.
    """
    if mode in GRASP_MODES:
        if acceptor is None:
            acceptor = Acceptor(cfg, scene, surface)
        tries = cfg.tries(mode) if tries is None else tries
        return sample_grasps(cfg, mode, scene, surface, [rng], blocked, acceptor, tries)[0]
    return sample_push(cfg, scene, surface, rng, blocked, 16 if tries is None else tries)
