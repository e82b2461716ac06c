"""Adaptive hull budget: more convex pieces where the collision surface needs them.

The fixed pipeline (CoACD at ``threshold``, then merge_by_volume down to ``max_convex_hull``)
is run first; when its collision surface is within the fidelity bound (``fidelity_p95``,
``fidelity_max``, stages/decompose/fidelity.py) its hulls are kept as they are. Otherwise:

1. the same CoACD parts are merged again with a surface guard: a merge whose merged hull adds
   exposed surface farther than ``fidelity_p95`` from the scan (a lid over a cavity, a bridge
   across a handle's hole) is taken only after every other, and not at all while at most
   ``hull_cap`` hulls remain;
   (skipped when the parts are already at most ``max_convex_hull``: nothing to merge);
2. while the result is still out of bound, CoACD runs again at a lower concavity threshold
   (times ``threshold_step``, down to ``min_threshold``; ``refine_mcts_iterations`` MCTS
   iterations): its parts follow thin walls and cavities more closely, and the guarded merge
   takes them down again.

3. if the result is still out of bound with the cap forcing blocked merges, its parts are
   merged again taking the blocked merges least far from the scan first (not by least added
   volume), and that is kept if less out of bound.
4. if the result is still out of bound, the merge may have capped narrow pits that CoACD's
   parts keep open: a hull over a pit 4-5 mm wide adds no far surface (its lid lies within
   the pit's radius of the rim, which step 1's guard allows) and little volume, but buries the
   pit's floor. For each threshold tried (its guarded merge's hulls), every hull over a scan
   sample farther than ``fidelity_max`` from the union's surface (fidelity.union_distance:
   exact) is split back into the parts it was merged from; the result is kept if no sample
   is left that far, it has at most ``hull_cap`` hulls and it is less out of bound than the
   best so far. (035_power_drill: CoACD's 39 parts at 0.05 leave its screw holes open, 5.85
   mm; merged to 24 hulls they are capped, 6.6 mm.)

Steps 1-3 keep the first result within bound, else the one least out of bound (``excess``;
props.json records whether it is within). A re-decomposition that does not cut the excess to
at most ``_PROGRESS`` of the best so far ends the refinement: the error it leaves is below what
a finer threshold resolves (the rounds left would cost whole CoACD runs for nothing). With
``hull_cap = max_convex_hull`` and ``min_threshold >= threshold`` there is no room to adapt:
the fixed pipeline's hulls are kept (and measured) whatever their fidelity.
Every step is deterministic (fixed seeds), so the hulls are a function of the mesh, the config
and the code.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np
import trimesh
from scipy.spatial import ConvexHull, cKDTree

from .config import DecomposeConfig
from .convex import coacd_parts, merge_parts
from .fidelity import (
    ON_TOLERANCE,
    SAMPLES,
    Fidelity,
    ScanSurface,
    hull_planes,
    measure_fidelity,
    union_distance,
)
from .procedural import TriMesh

__all__ = ["AdaptiveResult", "SurfaceGuard", "adaptive_hulls", "excess", "unmerge"]

#: A re-decomposition that leaves more than this fraction of the best excess over the bound
#: (``excess``) ends the refinement: lowering the threshold further is not reaching the error
#: (e.g. a drill's screw holes: its parts keep them open, the merge caps them; step 4).
_PROGRESS = 0.9

#: Scan samples the guard's nearest-point tree holds, and samples per merged hull it checks.
_SCAN_SAMPLES = 100_000
_HULL_SAMPLES = 128

#: A part lies in a merged hull when none of its vertices is farther than this [m] outside it
#: (the merged hull's vertices are its members' own: only rounding).
_MEMBER_TOLERANCE = 1e-7


class AdaptiveResult(NamedTuple):
    """Outcome of adaptive_hulls."""

    hulls: list[TriMesh]
    parts: list[TriMesh]  # the CoACD parts the hulls were merged from
    fidelity: Fidelity
    threshold: float  # CoACD threshold of those parts
    rounds: int  # 0: the fixed pipeline's hulls were within bound; k: k-th refinement


def _depth(eq: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Signed distance lower bound of points to a qhull hull (equations n.x + d, outward)."""
    return (pts @ eq[:, :3].T + eq[:, 3]).max(axis=1)


class SurfaceGuard:
    """Blocks a merge whose merged hull adds exposed surface far from the scan.

    The merged hull's surface is sampled; samples on or inside either member, or inside
    another live hull, are not new collision surface and are dropped; the merge is blocked
    when a remaining sample lies farther than ``limit`` [m] from the scan (the call returns
    that farthest distance, 0 when not blocked) (nearest of dense
    scan samples, which reads at most half their spacing high: the guard errs strict).
    """

    def __init__(self, scan: TriMesh, limit: float, seed: int = 0):
        tm = trimesh.Trimesh(scan.vertices, scan.faces, process=False)
        pts, _ = trimesh.sample.sample_surface(tm, _SCAN_SAMPLES, seed=seed)
        self.tree = cKDTree(np.asarray(pts, np.float64))
        self.limit = limit

    def __call__(
        self, merged: ConvexHull, members: tuple[ConvexHull, ConvexHull], others: list[ConvexHull]
    ) -> float:
        """0 where the merge adds no exposed surface beyond ``limit``, else the farthest such
        sample's distance [m] (the merger takes blocked merges least far first)."""
        tri = merged.points[merged.simplices]  # (F, 3, 3)
        area = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        rng = np.random.default_rng(0)
        pick = rng.choice(len(tri), _HULL_SAMPLES, p=area / area.sum())
        u, v = rng.random((2, _HULL_SAMPLES, 1))
        flip = (u + v) > 1
        u, v = np.where(flip, 1 - u, u), np.where(flip, 1 - v, v)
        t = tri[pick]
        pts = t[:, 0] + u * (t[:, 1] - t[:, 0]) + v * (t[:, 2] - t[:, 0])
        for hull in (*members, *others):
            pts = pts[_depth(hull.equations, pts) > ON_TOLERANCE]
            if len(pts) == 0:
                return 0.0
        far = float(self.tree.query(pts)[0].max())
        return far if far > self.limit else 0.0


def adaptive_hulls(
    scan: TriMesh, coarse: TriMesh, cfg: DecomposeConfig, first: tuple[list, list]
) -> AdaptiveResult:
    """The hulls of the fixed pipeline if within bound, else refined ones (module doc).

    Args:
        scan: the object's surface (the fidelity reference), [m], body frame.
        coarse: the mesh CoACD is given (same frame).
        cfg: decompose config.
        first: (hulls, parts) of the fixed pipeline at cfg.threshold.

    Raises:
        RuntimeError (and others from CoACD): CoACD failed on a refinement.
    """
    hulls, parts = first
    surface = ScanSurface(scan)  # one proximity tree and one set of scan samples for all rounds
    fid = measure_fidelity(surface, hulls)
    fixed = cfg.hull_cap <= cfg.max_convex_hull and cfg.min_threshold >= cfg.threshold
    if fid.within(cfg.fidelity_p95, cfg.fidelity_max) or cfg.merge != "volume" or fixed:
        return AdaptiveResult(hulls, parts, fid, cfg.threshold, 0)
    guard = SurfaceGuard(scan, cfg.fidelity_p95 * 1e-3)
    threshold, rounds = cfg.threshold, 0
    if len(parts) > cfg.max_convex_hull:  # round 1: the same parts, merged with the guard
        rounds = 1
        hulls = merge_parts(parts, cfg, guard)
        fid = measure_fidelity(surface, hulls)
    best = AdaptiveResult(hulls, parts, fid, threshold, rounds)
    tried = [best]  # each threshold's guarded merge, for step 4
    while not best.fidelity.within(cfg.fidelity_p95, cfg.fidelity_max):
        if threshold <= cfg.min_threshold:
            break
        threshold, rounds = _lower(threshold, cfg), rounds + 1
        step = dataclasses.replace(
            cfg, threshold=threshold, mcts_iterations=cfg.refine_mcts_iterations
        )
        parts = coacd_parts(coarse, step)
        hulls = merge_parts(parts, cfg, guard)
        fid = measure_fidelity(surface, hulls)
        tried.append(AdaptiveResult(hulls, parts, fid, threshold, rounds))
        before = excess(best.fidelity, cfg)
        if excess(fid, cfg) < before:
            best = AdaptiveResult(hulls, parts, fid, threshold, rounds)
        if excess(fid, cfg) > _PROGRESS * before:
            break  # no real progress: a finer threshold does not reach what is out of bound
    if not best.fidelity.within(cfg.fidelity_p95, cfg.fidelity_max) and (
        len(best.hulls) >= cfg.hull_cap and len(best.parts) > cfg.hull_cap
    ):  # the cap forced blocked merges: take those adding the least far surface instead
        hulls = merge_parts(best.parts, cfg, guard, least_far=True)
        fid = measure_fidelity(surface, hulls)
        if excess(fid, cfg) < excess(best.fidelity, cfg):
            best = best._replace(hulls=hulls, fidelity=fid, rounds=best.rounds + 1)
    if not best.fidelity.within(cfg.fidelity_p95, cfg.fidelity_max):
        best = _uncap(best, tried, cfg, surface)
    return best


def _uncap(
    best: AdaptiveResult, tried: list[AdaptiveResult], cfg: DecomposeConfig, surface: ScanSurface
) -> AdaptiveResult:
    """Step 4 (module doc): capped pits' hulls split back into their parts, per threshold."""
    rounds = best.rounds
    for merged in tried:
        far = union_distance(surface, merged.hulls) * 1e3 > cfg.fidelity_max
        if not far.any() or len(merged.parts) <= len(merged.hulls):
            continue  # nothing buried, or nothing was merged
        rounds += 1
        buried = surface.samples(SAMPLES, 1)[far]  # union_distance's scan samples
        hulls = unmerge(merged.hulls, merged.parts, buried)
        if (
            len(hulls) > cfg.hull_cap
            or (union_distance(surface, hulls) * 1e3 > cfg.fidelity_max).any()
        ):
            continue
        fid = measure_fidelity(surface, hulls)
        if excess(fid, cfg) < excess(best.fidelity, cfg):
            best = AdaptiveResult(hulls, merged.parts, fid, merged.threshold, rounds)
    return best


def unmerge(hulls: list[TriMesh], parts: list[TriMesh], points: np.ndarray) -> list[TriMesh]:
    """``hulls`` with each hull that holds one of ``points`` replaced (in its place) by the
    parts it was merged from: those whose vertices all lie in it (the first such hull's)."""
    planes = [hull_planes(h) for h in hulls]
    homo = np.concatenate([points, np.ones((len(points), 1))], axis=1)
    culprit = [bool(((homo @ p.T).max(axis=1) < 0).any()) for p in planes]
    members: dict[int, list[TriMesh]] = {k: [] for k, c in enumerate(culprit) if c}
    for part in parts:
        homo = np.concatenate([part.vertices, np.ones((len(part.vertices), 1))], axis=1)
        for k, p in enumerate(planes):
            if (homo @ p.T).max() <= _MEMBER_TOLERANCE:
                if k in members:
                    members[k].append(part)
                break
    out: list[TriMesh] = []
    for k, hull in enumerate(hulls):
        out.extend(members[k] if members.get(k) else [hull])
    return out


def excess(fid: Fidelity, cfg: DecomposeConfig) -> float:
    """How far [mm] a fidelity lies outside the bound: the larger of p95's and max's
    excess over their bounds (0 when within)."""
    return max(fid.p95 - cfg.fidelity_p95, fid.max - cfg.fidelity_max, 0.0)


def _lower(threshold: float, cfg: DecomposeConfig) -> float:
    return max(cfg.min_threshold, round(threshold * cfg.threshold_step, 6))
