"""Force-closure quality of a set of frictional point contacts (Ferrari–Canny epsilon).

Each contact i at point p_i with inward normal -n_i (n_i the surface's outward normal) can push
on the object with any force in its Coulomb cone of coefficient mu_i, linearised by ``edges``
unit-normal-force edge vectors. Each edge f gives the primitive wrench (f, (p_i - c) x f / r)
about the centre of mass c, torques scaled by the object's radius r so forces and torques share
units. The grasp is in force closure iff the origin lies strictly inside the convex hull of the
primitive wrenches; the epsilon quality (L1 grasp wrench space: the contacts' normal forces sum
to at most 1) is the radius of the largest origin-centred ball inside that hull, the weakest
disturbance wrench the grasp resists per unit of total squeeze. It is 0 for a grasp that cannot
resist every wrench: one contact, two point contacts (nothing resists a torque about the line
joining them), all normals in one half-space, a friction cone that misses the opposing contact.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull, QhullError

__all__ = ["cone_edges", "epsilon_quality", "primitive_wrenches"]


def cone_edges(normal: np.ndarray, mu: float, edges: int = 8) -> np.ndarray:
    """Unit-normal-force edges of the friction cone pushing along ``-normal``.  # (edges, 3)

    Args:
        normal: outward surface normal at the contact.  # (3,)
        mu: Coulomb friction coefficient (>= 0).
        edges: edges of the inscribed polyhedral cone (>= 3).
    """
    n = np.asarray(normal, dtype=np.float64)
    n = n / np.linalg.norm(n)
    helper = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    t1 = np.cross(n, helper)
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(n, t1)
    a = 2.0 * np.pi * np.arange(edges) / edges
    return -n + mu * (np.cos(a)[:, None] * t1 + np.sin(a)[:, None] * t2)


def primitive_wrenches(
    points: np.ndarray,
    normals: np.ndarray,
    mu: np.ndarray | float,
    center: np.ndarray,
    radius: float,
    edges: int = 8,
) -> np.ndarray:
    """The primitive contact wrenches (force, torque / radius).  # (C * edges, 6)

    Args:
        points: contact points.  # (C, 3)
        normals: outward surface normals there.  # (C, 3)
        mu: friction coefficient, one or per contact.  # () or (C,)
        center: the point torques are taken about (the centre of mass).  # (3,)
        radius: torque scale [m] (> 0), e.g. the object's largest extent from ``center``.
        edges: friction cone edges per contact.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    mu = np.broadcast_to(np.asarray(mu, dtype=np.float64), (len(points),))
    out = []
    normals = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    for p, n, m in zip(points, normals, mu, strict=True):
        f = cone_edges(n, float(m), edges)
        out.append(np.hstack([f, np.cross(p - center, f) / radius]))
    return np.concatenate(out) if out else np.zeros((0, 6))


def epsilon_quality(
    points: np.ndarray,
    normals: np.ndarray,
    mu: np.ndarray | float,
    center: np.ndarray,
    radius: float,
    edges: int = 8,
) -> float:
    """Ferrari–Canny epsilon of the contacts (0 when not in force closure).

    Args: as :func:`primitive_wrenches`.

    Returns:
        The distance from the origin to the nearest facet of the primitive wrenches' convex hull
        (same units as a unit normal force), 0 when the origin is not strictly inside it.
    """
    if radius <= 0:
        raise ValueError(f"torque scale radius must be > 0, got {radius}")
    w = primitive_wrenches(points, normals, mu, center, radius, edges)
    if len(w) < 7 or np.linalg.matrix_rank(w, tol=1e-9) < 6:
        return 0.0  # the wrenches span less than the 6-D wrench space: some wrench is free
    try:
        hull = ConvexHull(w)
    except QhullError:
        return 0.0
    # facets: normal . x + offset <= 0 inside (unit normals); the origin's margin to each
    margin = -hull.equations[:, -1]
    return float(max(margin.min(), 0.0))
