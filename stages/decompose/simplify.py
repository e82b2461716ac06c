"""Face-count reduction that always reaches its target: quadric decimation, vertex clustering.

Quadric edge collapse (fast-simplification) keeps shape best, but it can stall far above its
target: on a 200k-face UV sphere (pole fans of slivers) a 2,000-face target gave 7,342 faces
and half the volume, on a 2M-face one 64,302 faces. Collapses there are refused by the
simplifier's flip/sliver test until its error threshold (absolute, growing with every pass)
admits collapses that cut whole features. Vertex clustering on a regular grid has no such
failure mode: it merges every vertex of a cell into one (their mean) and drops the faces that
collapse, so a coarser grid always means fewer faces. :func:`reduce_faces` runs quadric
decimation and, only when it misses the target, clusters first (to well-shaped triangles, a
few times the target) and decimates again, clustering to the target itself as the last resort.
"""

from __future__ import annotations

from collections.abc import Callable

import fast_simplification
import numpy as np

from .procedural import TriMesh

__all__ = ["cluster_to", "cluster_vertices", "quadric", "reduce_faces"]

#: Finest grid tried by cluster_to (cells along the largest extent).
_MAX_CELLS = 1 << 14


def quadric(mesh: TriMesh, target_faces: int) -> TriMesh:
    """fast-simplification's quadric decimation towards ``target_faces`` (may stop above it)."""
    v, f = fast_simplification.simplify(
        mesh.vertices.astype(np.float64),
        mesh.faces.astype(np.int64),
        target_reduction=1.0 - target_faces / len(mesh.faces),
    )
    return TriMesh(np.asarray(v, np.float64), np.asarray(f, np.int64))


def _cluster_ids(vertices: np.ndarray, cells: int) -> np.ndarray:
    lo = vertices.min(axis=0)
    size = max(float(np.ptp(vertices, axis=0).max()), 1e-300) / cells
    k = np.minimum(np.floor((vertices - lo) / size).astype(np.int64), cells)
    n = cells + 1
    _, ids = np.unique(k[:, 0] + n * (k[:, 1] + n * k[:, 2]), return_inverse=True)
    return ids.ravel()


def _surviving(faces: np.ndarray, ids: np.ndarray) -> np.ndarray:
    g = ids[faces]
    return g[(g[:, 0] != g[:, 1]) & (g[:, 1] != g[:, 2]) & (g[:, 0] != g[:, 2])]


def cluster_vertices(mesh: TriMesh, cells: int) -> TriMesh:
    """Merges the vertices in each cell of a grid with ``cells`` cells along the largest extent
    into their mean; faces that lose a corner are dropped (duplicates are left to cleaning)."""
    ids = _cluster_ids(mesh.vertices, cells)
    count = np.bincount(ids)
    v = np.stack([np.bincount(ids, mesh.vertices[:, i]) for i in range(3)], axis=1)
    return TriMesh(v / count[:, None], _surviving(mesh.faces, ids))


def cluster_to(mesh: TriMesh, max_faces: int) -> TriMesh:
    """Vertex clustering on the finest grid (bisection on the cell count) that leaves at most
    ``max_faces`` faces; ``mesh`` itself when it has no more than that."""
    if len(mesh.faces) <= max_faces:
        return mesh
    lo, hi = 1, _MAX_CELLS  # faces(lo) <= max_faces is assumed (one cell: no face survives)
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if len(_surviving(mesh.faces, _cluster_ids(mesh.vertices, mid))) <= max_faces:
            lo = mid
        else:
            hi = mid
    return cluster_vertices(mesh, lo)


def reduce_faces(mesh: TriMesh, target_faces: int, clean: Callable[[TriMesh], TriMesh]) -> TriMesh:
    """A cleaned mesh of at most ``target_faces`` faces (module docstring for the method).

    Args:
        mesh: cleaned mesh with more than ``target_faces`` faces.
        target_faces: bound on the result's face count (> 0).
        clean: the cleaning applied after each reduction (merges, drops degenerate faces).
    """
    out = clean(quadric(mesh, target_faces))
    if len(out.faces) <= target_faces:
        return out  # the usual case: quadric decimation reached its target
    pre = clean(cluster_to(mesh, 4 * target_faces))
    out = clean(quadric(pre, target_faces)) if len(pre.faces) > target_faces else pre
    if len(out.faces) > target_faces:
        out = clean(cluster_to(out, target_faces))
    return out
