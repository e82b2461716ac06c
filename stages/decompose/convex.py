"""Convex decomposition with CoACD, and the volume of the resulting hull set."""

from __future__ import annotations

from typing import NamedTuple

import coacd
import manifold3d as m3d
import numpy as np
import trimesh

from .config import DecomposeConfig
from .merge import Guard, merge_by_volume
from .procedural import TriMesh

__all__ = [
    "ConvexResult",
    "coacd_parts",
    "decompose_convex",
    "hull_union_volume",
    "merge_parts",
    "run_coacd_default",
]

#: Hulls smaller than this fraction of the total hull volume are dropped (slivers that only
#: make MuJoCo's mesh inertia ill-conditioned and add no contact surface of note).
_MIN_HULL_FRACTION = 1e-4

coacd.set_log_level("error")


class ConvexResult(NamedTuple):
    """Outcome of decompose_convex."""

    hulls: list[TriMesh]  # the final convex hulls (at most max_convex_hull)
    parts: list[TriMesh]  # CoACD's own hulls before merge_by_volume (== hulls for 'coacd')


def _convex(vertices: np.ndarray) -> TriMesh | None:
    """Exact convex hull (outward winding) of a point set, or None if it is degenerate."""
    try:
        hull = trimesh.convex.convex_hull(vertices, qhull_options="QbB Pp Qt")
    except Exception:  # qhull raises on flat or tiny point sets
        return None
    if hull.volume <= 0:
        return None
    return TriMesh(np.asarray(hull.vertices, np.float64), np.asarray(hull.faces, np.int64))


def decompose_convex(mesh: TriMesh, cfg: DecomposeConfig) -> ConvexResult:
    """Runs CoACD with the config's parameters and returns clean convex hulls.

    Args:
        mesh: cleaned (and usually decimated) mesh in [m].
        cfg: decompose config (threshold, max_convex_hull, merge, preprocess_*, resolution,
            mcts_*, max_ch_vertex, seed). With merge='volume' CoACD runs uncapped and without
            its own concavity-based merge pass (its parts go straight to merge_by_volume, which
            merges them down to max_convex_hull by least added volume; CoACD's pass would only
            pre-merge them by a different criterion and costs ~30 % of CoACD's time on real
            scans). With merge='coacd' CoACD's merge caps the count itself.

    Returns:
        ConvexResult: the final hulls (each re-hulled with qhull so it is exactly convex and
        outward wound, ordered as CoACD returned them, a merged hull in its first part's
        place, slivers removed) and CoACD's parts before the volume merge.
    """
    pieces = coacd_parts(mesh, cfg)
    return ConvexResult(merge_parts(pieces, cfg), pieces)


def coacd_parts(mesh: TriMesh, cfg: DecomposeConfig) -> list[TriMesh]:
    """CoACD's parts (uncapped and unmerged with merge='volume'), re-hulled, slivers dropped."""
    by_volume = cfg.merge == "volume"
    parts = coacd.run_coacd(
        coacd.Mesh(mesh.vertices, mesh.faces),
        threshold=cfg.threshold,
        max_convex_hull=-1 if by_volume else cfg.max_convex_hull,
        preprocess_mode=cfg.preprocess_mode,
        preprocess_resolution=cfg.preprocess_resolution,
        resolution=cfg.resolution,
        mcts_nodes=cfg.mcts_nodes,
        mcts_iterations=cfg.mcts_iterations,
        mcts_max_depth=cfg.mcts_max_depth,
        max_ch_vertex=cfg.max_ch_vertex,
        merge=not by_volume,
        seed=cfg.seed,
    )
    return _drop_slivers([h for h in (_convex(np.asarray(v)) for v, _ in parts) if h is not None])


def merge_parts(
    pieces: list[TriMesh],
    cfg: DecomposeConfig,
    guard: Guard | None = None,
    least_far: bool = False,
) -> list[TriMesh]:
    """The parts merged by least added volume down to max_convex_hull (merge='volume'); with a
    guard, blocked merges only while more than hull_cap remain, with ``least_far`` those least
    far from the scan first (merge.merge_by_volume)."""
    if cfg.merge != "volume" or len(pieces) <= cfg.max_convex_hull:
        return pieces
    merged = merge_by_volume(
        [h.vertices for h in pieces],
        cfg.max_convex_hull,
        cfg.max_ch_vertex,
        guard=guard,
        limit=cfg.hull_cap if guard is not None else 0,
        least_far=least_far,
    )
    return _drop_slivers([h for h in (_convex(p) for p in merged.hulls) if h is not None])


def _drop_slivers(hulls: list[TriMesh]) -> list[TriMesh]:
    if not hulls:
        return []
    volumes = np.array([_volume(h) for h in hulls])
    keep = volumes >= _MIN_HULL_FRACTION * volumes.sum()
    return [h for h, k in zip(hulls, keep, strict=True) if k]


def run_coacd_default(mesh: TriMesh, seed: int = 0) -> list[TriMesh]:
    """Plain CoACD with its default parameters (the benchmark baseline)."""
    parts = coacd.run_coacd(coacd.Mesh(mesh.vertices, mesh.faces), seed=seed)
    return [TriMesh(np.asarray(v, np.float64), np.asarray(f, np.int64)) for v, f in parts]


def _volume(hull: TriMesh) -> float:
    return float(trimesh.Trimesh(hull.vertices, hull.faces, process=False).volume)


def hull_union_volume(hulls: list[TriMesh]) -> float:
    """Volume of the union of convex hulls in [m^3] (overlaps counted once)."""
    if not hulls:
        return 0.0
    solids = [m3d.Manifold.hull_points(np.asarray(h.vertices, np.float64)) for h in hulls]
    return float(m3d.Manifold.batch_boolean(solids, m3d.OpType.Add).volume())
