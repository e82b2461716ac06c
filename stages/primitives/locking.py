"""Locked fingers: Task-B episodes in which some fingers are held curled throughout.

In a composite rollout a Task-B base policy starts where Task A left the hand: the fingers the
pair's mask preserves stay curled around the held object and never follow Task B's commands.
A Task-B skill listed in ``primitives.lock.skills`` also learns from such episodes: a share
``fraction`` of its demonstrations start with a random subset of the fingers locked at a random
curl, for the whole episode. The environment writes the locked joints' targets itself
(:attr:`~stages.primitives.task_b_env.FixtureEnv.locked`), so the expert's labels on them are
the locked values, and the policy reads the curled joints it will read in the composite (the
``measured`` view).

Which subsets may be locked is the expert's rule (:meth:`~stages.primitives.skill.Expert.
can_lock`: the hook needs two of its three fingers, the press its index finger). A locked
joint's target is ``open + u * curl * (upper - open)`` with ``u`` uniform in [0, 1) per joint:
between the open hand and ``curl`` of the way to the joint's upper limit, the flexion side.
"""

from __future__ import annotations

import itertools
from typing import NamedTuple

import numpy as np

__all__ = ["FingerLock", "draw_lock", "lockable_sets"]


class FingerLock(NamedTuple):
    """Fingers held at fixed joint targets for a whole episode.

    Attributes:
        fingers: the locked fingers' names (the hand's order).
        index: their joints' indices in the hand's finger-joint vector.  # (k,)
        q: the joints' targets [rad].  # (k,)
    """

    fingers: tuple[str, ...]
    index: np.ndarray
    q: np.ndarray

    def label(self) -> str:
        """The locked fingers as one token (``"rf,lf,th"``)."""
        return ",".join(self.fingers)


def _finger_slices(hand) -> dict[str, list[int]]:
    out, k = {}, 0
    for f in hand.fingers:
        out[f.name] = list(range(k, k + len(f.joints)))
        k += len(f.joints)
    return out


def lockable_sets(hand, expert_cls) -> list[tuple[str, ...]]:
    """Every non-empty subset of the hand's fingers (the hand's order) that ``expert_cls`` can
    work with locked."""
    names = [f.name for f in hand.fingers]
    subsets = [s for r in range(1, len(names) + 1) for s in itertools.combinations(names, r)]
    return [s for s in subsets if expert_cls.can_lock(frozenset(s))]


def draw_lock(
    rng: np.random.Generator, hand, expert_cls, open_q: np.ndarray, upper: np.ndarray, curl: float
) -> FingerLock:
    """One lock: a subset uniform over :func:`lockable_sets`, each joint's target uniform
    between ``open_q`` and ``curl`` of the way to ``upper`` (the module docstring).

    Args:
        rng: the episode's lock generator.
        hand: the hand spec (its fingers' names and joints).
        expert_cls: the skill's expert class (its :meth:`can_lock` rule).
        open_q: the open hand's finger-joint targets [rad].  # (n_joints,)
        upper: the finger joints' upper limits [rad].  # (n_joints,)
        curl: how far toward ``upper`` a target may go, in (0, 1].

    Raises:
        ValueError: the expert can lock no subset.
    """
    sets = lockable_sets(hand, expert_cls)
    if not sets:
        raise ValueError(f"{expert_cls.__name__} cannot work with any finger locked")
    fingers = sets[int(rng.integers(len(sets)))]
    slices = _finger_slices(hand)
    index = np.array([j for f in fingers for j in slices[f]], dtype=np.int64)
    u = rng.random(len(index))
    q = open_q[index] + u * curl * (upper[index] - open_q[index])
    return FingerLock(tuple(fingers), index, q)
