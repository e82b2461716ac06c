"""Greedy merge of convex hulls down to a cap, by least added volume.

CoACD's own merge (``max_convex_hull``) picks the pair with the smallest concavity metric, a
surface-distance measure. On thin curved walls (bowls, mugs, hollow bricks) that happily merges
two wall pieces whose joint hull fills the hollow side, and the union volume grows by a multiple
of the wall volume. Here CoACD runs uncapped and the pair whose merged hull adds the least volume
is merged instead:

    added(i, j) = vol(hull(H_i u H_j)) - vol(H_i u H_j)
    vol(H_i u H_j) = V_i + V_j - vol(H_i n H_j)

Hull volumes are exact (qhull); the pairwise intersection is exact (manifold3d) and only
computed for hulls whose bounding boxes overlap. Only pairs whose boxes, padded by a small gap,
overlap are candidates (neighbours), unless no candidates remain. Ties break on hull indices,
so the result is deterministic.

With a ``guard`` (the adaptive hull budget, stages/decompose/adaptive.py) a merge the guard
blocks (its merged hull would add surface too far from the object's) is taken only after every
unblocked one (with ``least_far``, blocked ones least bad first: the guard says how bad), and
not at all while
at most ``limit`` hulls remain: the count then stops above ``cap`` where the surface needs the
pieces. Without a guard, or where the guard blocks none of
the merges taken, the merges are exactly those of the unguarded run.
"""

from __future__ import annotations

import heapq
from collections.abc import Callable
from typing import NamedTuple

import manifold3d as m3d
import numpy as np
from scipy.spatial import ConvexHull

__all__ = ["MergeResult", "merge_by_volume"]

#: Neighbour gap as a fraction of the bounding-box diagonal of all hulls.
_GAP_FRACTION = 0.02


class MergeResult(NamedTuple):
    """Outcome of merge_by_volume."""

    hulls: list[np.ndarray]  # each (V_k, 3) hull vertices [m]
    added_volume: float  # sum of the accepted merges' added volume [m^3]
    merges: int  # number of pair merges done


#: guard(merged hull, its members' hulls, the other live hulls) -> > 0 (or True) to block the
#: merge, the larger the worse (blocked merges are taken least bad first); 0 (False): not blocked;
#: each hull a scipy ConvexHull
Guard = Callable[[ConvexHull, tuple[ConvexHull, ConvexHull], list[ConvexHull]], float]


def _qhull(points: np.ndarray) -> ConvexHull:
    return ConvexHull(points, qhull_options="Qt")


def _hull(points: np.ndarray) -> tuple[np.ndarray, float]:
    hull = _qhull(points)
    return np.ascontiguousarray(points[hull.vertices]), float(hull.volume)


def _boxes_overlap(lo_a, hi_a, lo_b, hi_b) -> bool:
    return bool(np.all(lo_a <= hi_b) and np.all(lo_b <= hi_a))


class _Merger:
    """The live hulls of one merge_by_volume run and the heap of candidate pair merges.

    Hulls are never removed: a merge appends the merged hull and marks its two members dead,
    so indices stay stable and ties break on them deterministically.
    """

    def __init__(
        self,
        pts: list[np.ndarray],
        vols: list[float],
        max_vertices: int,
        guard: Guard | None,
        least_far: bool = False,
    ) -> None:
        self.pts = pts
        self.vols = vols
        self.max_vertices = max_vertices
        self.guard = guard
        self.least_far = least_far
        self.solids: list[m3d.Manifold | None] = [None] * len(pts)
        every = np.concatenate(pts)
        self.pad = _GAP_FRACTION * float(np.linalg.norm(np.ptp(every, axis=0)))
        self.lo = [p.min(axis=0) for p in pts]
        self.hi = [p.max(axis=0) for p in pts]
        self.order = list(range(len(pts)))  # first-appearance rank of each hull's oldest member
        self.alive = [True] * len(pts)
        self.heap: list[tuple[int, int, float, int, int]] = []
        self.qhulls: dict[int, ConvexHull] = {}

    def solid(self, k: int) -> m3d.Manifold:
        if self.solids[k] is None:
            self.solids[k] = m3d.Manifold.hull_points(self.pts[k])
        return self.solids[k]

    def qhull(self, k: int) -> ConvexHull:
        if k not in self.qhulls:
            self.qhulls[k] = _qhull(self.pts[k])
        return self.qhulls[k]

    def blocked(self, i: int, j: int, merged: ConvexHull) -> float:
        if self.guard is None:
            return 0.0
        corners = merged.points[merged.vertices]
        m_lo, m_hi = corners.min(axis=0), corners.max(axis=0)
        los, his = np.asarray(self.lo), np.asarray(self.hi)
        near = np.all(los <= m_hi, axis=1) & np.all(m_lo <= his, axis=1)
        alive = self.alive
        others = [self.qhull(k) for k in np.flatnonzero(near) if alive[k] and k not in (i, j)]
        return float(self.guard(merged, (self.qhull(i), self.qhull(j)), others))

    def push(self, i: int, j: int, force: bool = False) -> None:
        """Adds the candidate merge of hulls i and j (only neighbours unless ``force``)."""
        lo, hi = self.lo, self.hi
        if not force and not _boxes_overlap(lo[i] - self.pad, hi[i] + self.pad, lo[j], hi[j]):
            return
        hull = _qhull(np.concatenate([self.pts[i], self.pts[j]]))
        overlap = 0.0
        if _boxes_overlap(lo[i], hi[i], lo[j], hi[j]):
            overlap = float((self.solid(i) ^ self.solid(j)).volume())
        added = float(hull.volume) - (self.vols[i] + self.vols[j] - overlap)
        too_big = int(self.max_vertices > 0 and len(hull.vertices) > self.max_vertices)
        far = self.blocked(i, j, hull)
        rank = far if self.least_far else 0.0
        heapq.heappush(self.heap, (int(far > 0), rank, too_big, added, i, j))

    def live(self) -> list[int]:
        return [k for k in range(len(self.pts)) if self.alive[k]]

    def push_all(self, live: list[int], force: bool) -> None:
        for a, i in enumerate(live):
            for j in live[a + 1 :]:
                self.push(i, j, force=force)

    def merge(self, i: int, j: int) -> None:
        """Replaces hulls i and j by their hull and pushes its candidate merges."""
        merged, volume = _hull(np.concatenate([self.pts[i], self.pts[j]]))
        self.alive[i] = self.alive[j] = False
        k = len(self.pts)
        self.pts.append(merged)
        self.vols.append(volume)
        self.solids.append(None)
        self.lo.append(merged.min(axis=0))
        self.hi.append(merged.max(axis=0))
        self.order.append(min(self.order[i], self.order[j]))
        self.alive.append(True)
        for m in range(k):
            if self.alive[m]:
                self.push(m, k)

    def run(self, cap: int, limit: int) -> tuple[float, int]:
        """Merges down to ``cap`` hulls (module docstring); returns (added volume, merges)."""
        heap, alive = self.heap, self.alive
        self.push_all(list(range(len(self.pts))), force=False)
        count, total, merges = len(self.pts), 0.0, 0
        while count > cap:
            if not heap:  # the neighbour graph is disconnected: every pair becomes a candidate
                self.push_all(self.live(), force=True)
            if heap[0][0] and count <= limit:
                if not (alive[heap[0][4]] and alive[heap[0][5]]):
                    heapq.heappop(heap)
                    continue
                break  # every merge left is blocked and the count is within the limit
            _, _, _, added, i, j = heapq.heappop(heap)
            if not (alive[i] and alive[j]):
                continue
            self.merge(i, j)
            count -= 1
            merges += 1
            total += added
        return total, merges


def merge_by_volume(
    hulls: list[np.ndarray],
    cap: int,
    max_vertices: int = 0,
    guard: Guard | None = None,
    limit: int = 0,
    least_far: bool = False,
) -> MergeResult:
    """Merges convex hulls pairwise until at most ``cap`` remain.

    Args:
        hulls: convex point sets, each (V_k, 3) [m], non-degenerate.
        cap: most hulls to return (>= 1) without a guard; with one, the count merging aims at.
        max_vertices: merges whose hull has more vertices than this are taken only when no
            other candidate is left (0 = no limit).
        guard: blocks merges (module docstring); None = none blocked.
        limit: with a guard, most hulls to return (blocked merges are taken while more remain;
            at least ``cap``).
        least_far: blocked merges are taken least bad first (the guard's value), instead of
            by least added volume like the others.

    Returns:
        The hulls (merged ones as their hull vertices), ordered by first appearance of their
        oldest member, the total added volume and the merge count.

    Raises:
        ValueError: cap < 1 or max_vertices < 0.
    """
    if cap < 1:
        raise ValueError(f"merge cap={cap} is invalid; valid: an integer >= 1")
    if max_vertices < 0:
        raise ValueError(f"merge max_vertices={max_vertices} is invalid; valid: 0 (off) or >= 1")
    pts: list[np.ndarray] = []
    vols: list[float] = []
    for h in hulls:
        p, v = _hull(np.asarray(h, np.float64))
        pts.append(p)
        vols.append(v)
    if len(pts) <= cap:
        return MergeResult(pts, 0.0, 0)
    merger = _Merger(pts, vols, max_vertices, guard, least_far)
    total, merges = merger.run(cap, max(limit, cap))
    live = sorted(merger.live(), key=lambda k: merger.order[k])
    return MergeResult([merger.pts[k] for k in live], total, merges)
