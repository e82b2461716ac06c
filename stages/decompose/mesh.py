"""Mesh loading, cleaning, unit checks, decimation and filled-volume mass properties.

Real scans (YCB google_16k/tsdf) are not watertight, repeat vertices along texture seams and
name .mtl/texture files that may be absent. OBJ files are therefore parsed here for geometry only
(``v`` and ``f`` records; materials, texture coordinates and normals are ignored), and other
formats go through trimesh with materials skipped.

Filled volume (the volume the object occupies if its surface is taken as the boundary of a solid):

1. closed meshes (every edge shared by an even number of faces, consistent winding): exact
   divergence-theorem volume and inertia of the closed surface;
2. open meshes whose boundary is a set of simple loops: each loop is closed by a fan around its
   centroid (exact for planar openings, close for the small holes of real scans), then as 1;
3. otherwise: the generalized winding number w(x) (Jacobson et al. 2013) is evaluated on a
   regular grid of cell centres over the bounding box, a cell is inside when w > 1/2, and volume,
   centre of mass and inertia are summed over the inside cells. The winding number degrades
   gracefully with holes and seams (an opening reads as w ~ 1/2 across it), which makes it the
   robust choice for open scans.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np
import trimesh

from .procedural import TriMesh
from .simplify import reduce_faces

__all__ = [
    "MassProps",
    "MeshError",
    "UnitResult",
    "check_units",
    "clean_mesh",
    "decimate",
    "load_mesh",
    "fill_holes",
    "mass_properties",
    "winding_number",
]

_MM_SCALE = 1e-3


class MeshError(ValueError):
    """Bad input mesh; the message is one line naming the file and what is wrong.

    ``reason`` is the kind of problem, the rejection reason the decompose stage records:
    unreadable_mesh, empty_mesh, bad_mesh, degenerate_mesh, bad_units, coacd_failed,
    self_check_failed, source_changed.
    """

    def __init__(self, message: str, reason: str = "bad_mesh"):
        super().__init__(message)
        self.reason = reason


class UnitResult(NamedTuple):
    """Outcome of the unit check."""

    mesh: TriMesh  # in [m]
    scale: float  # factor applied to the input coordinates (1.0 or 1e-3)
    note: str  # '' or what was converted


class MassProps(NamedTuple):
    """Unit-density mass properties of the filled volume."""

    volume: float  # [m^3]
    com: np.ndarray  # (3,) centre of mass [m]
    inertia: np.ndarray  # (3, 3) inertia about the com for density 1 [kg m^2 / (kg/m^3)]
    method: str  # "closed", "hole_filled" or "winding"


#: Records converted to arrays at a time while parsing an OBJ (bounds the parser's memory).
_BATCH = 100_000


def _parse_obj(path: Path, name: str) -> TriMesh:
    """Geometry of an OBJ file; records go to arrays in batches (a 2M-face scan needs a few
    hundred MB as Python lists, ~30 bytes a number, against 8 in an array)."""
    vert_blocks: list[np.ndarray] = []
    face_blocks: list[np.ndarray] = []
    vertices: list[list[bytes]] = []
    faces: list[tuple[int, int, int]] = []
    n_before = 0  # vertices in earlier blocks

    def flush_vertices() -> None:
        nonlocal n_before
        try:
            vert_blocks.append(np.array(vertices, dtype=np.float64).reshape(-1, 3))
        except ValueError:
            raise MeshError(
                f"{name}: malformed vertex record (need 3 numbers per 'v')", "unreadable_mesh"
            ) from None
        n_before += len(vertices)
        vertices.clear()

    with path.open("rb") as fh:
        for lineno, line in enumerate(fh, 1):
            if line.startswith(b"v "):
                vertices.append(line.split()[1:4])
                if len(vertices) >= _BATCH:
                    flush_vertices()
            elif line.startswith(b"f "):
                try:
                    idx = [int(tok.split(b"/")[0]) for tok in line.split()[1:]]
                except ValueError:
                    raise MeshError(
                        f"{name}: malformed face record on line {lineno}", "unreadable_mesh"
                    ) from None
                n = n_before + len(vertices)
                idx = [i - 1 if i > 0 else n + i for i in idx]
                faces.extend((idx[0], idx[k], idx[k + 1]) for k in range(1, len(idx) - 1))
                if len(faces) >= _BATCH:
                    face_blocks.append(np.array(faces, dtype=np.int64).reshape(-1, 3))
                    faces.clear()
    flush_vertices()
    face_blocks.append(np.array(faces, dtype=np.int64).reshape(-1, 3))
    return TriMesh(np.concatenate(vert_blocks), np.concatenate(face_blocks))


def load_mesh(path: str | Path, name: str | None = None) -> TriMesh:
    """Loads the geometry of a mesh file (OBJ parsed here; STL/PLY/OFF/GLB via trimesh).

    Args:
        path: mesh file.
        name: how messages name the file (default: the path).

    Returns:
        The raw triangle mesh, coordinates as stored in the file.

    Raises:
        MeshError: missing, empty or unreadable file, no triangles, bad indices, NaN/inf vertices.
    """
    path = Path(path)
    name = str(path) if name is None else name
    if not path.is_file():
        raise MeshError(f"{name}: mesh file does not exist", "unreadable_mesh")
    if path.stat().st_size == 0:
        raise MeshError(f"{name}: mesh file is empty", "empty_mesh")
    if path.suffix.lower() == ".obj":
        try:
            mesh = _parse_obj(path, name)
        except UnicodeDecodeError:
            raise MeshError(f"{name}: not a text OBJ file", "unreadable_mesh") from None
        except OSError as exc:
            raise MeshError(f"{name}: cannot read ({exc.strerror})", "unreadable_mesh") from None
    else:
        try:
            loaded = trimesh.load(path, force="mesh", process=False, skip_materials=True)
        except Exception as exc:  # trimesh raises many types for garbage input
            msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise MeshError(f"{name}: not a readable mesh ({msg})", "unreadable_mesh") from None
        mesh = TriMesh(
            np.asarray(getattr(loaded, "vertices", np.zeros((0, 3))), dtype=np.float64),
            np.asarray(getattr(loaded, "faces", np.zeros((0, 3))), dtype=np.int64),
        )
    if len(mesh.vertices) == 0 or len(mesh.faces) == 0:
        raise MeshError(
            f"{name}: not a mesh (found {len(mesh.vertices)} vertices, "
            f"{len(mesh.faces)} triangles; need both)",
            "empty_mesh",
        )
    if not np.isfinite(mesh.vertices).all():
        bad = int((~np.isfinite(mesh.vertices)).any(axis=1).sum())
        raise MeshError(f"{name}: {bad} vertices have NaN or infinite coordinates")
    if mesh.faces.min() < 0 or mesh.faces.max() >= len(mesh.vertices):
        raise MeshError(f"{name}: face indices out of range [1, {len(mesh.vertices)}]")
    return mesh


def clean_mesh(mesh: TriMesh, name: str = "mesh") -> TriMesh:
    """Merges coincident vertices, drops degenerate/duplicate faces, makes winding consistent.

    The winding is oriented so that the enclosed signed volume is positive (normals outward).

    Args:
        mesh: raw mesh.
        name: used in error messages (usually the file path).

    Raises:
        MeshError: nothing is left after cleaning.
    """
    try:
        tm = trimesh.Trimesh(mesh.vertices, mesh.faces, process=True, validate=True)
        tm.remove_unreferenced_vertices()
        if len(tm.faces) == 0:
            raise MeshError(f"{name}: all faces are degenerate (zero area)", "degenerate_mesh")
        trimesh.repair.fix_winding(tm)
        with np.errstate(invalid="ignore", divide="ignore"):
            flipped = tm.volume < 0
        if flipped:
            tm.invert()
    except MeshError:
        raise
    except Exception as exc:  # trimesh/networkx on a mesh beyond repair
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise MeshError(f"{name}: mesh cannot be repaired ({msg})", "bad_mesh") from None
    return TriMesh(np.asarray(tm.vertices, dtype=np.float64), np.asarray(tm.faces, np.int64))


def check_units(
    mesh: TriMesh, units: str, min_extent: float, max_extent: float, name: str = "mesh"
) -> UnitResult:
    """Checks (and optionally converts) the length unit of a mesh.

    Args:
        mesh: mesh as loaded.
        units: "m" (trust metres), "mm" (convert), "auto_reject" (reject plainly-millimetre
            meshes), "auto_convert" (convert them).
        min_extent: smallest plausible largest extent in [m].
        max_extent: largest plausible extent in [m].
        name: used in error messages.

    Raises:
        MeshError: implausible size, or a millimetre mesh under "auto_reject".
    """
    extent = float(np.ptp(mesh.vertices, axis=0).max())
    scale, note = 1.0, ""
    if units == "mm":
        scale, note = _MM_SCALE, "converted from mm (units='mm')"
    elif units in ("auto_reject", "auto_convert") and extent > max_extent:
        if min_extent <= extent * _MM_SCALE <= max_extent:
            if units == "auto_reject":
                raise MeshError(
                    f"{name}: largest extent {extent:.4g} is implausible in metres (max "
                    f"{max_extent} m) and looks like millimetres; set units='mm' or "
                    "'auto_convert'",
                    "bad_units",
                )
            scale, note = _MM_SCALE, f"converted from mm (extent {extent:.4g} > {max_extent} m)"
    size = extent * scale
    if units != "m" and not (min_extent <= size <= max_extent):
        raise MeshError(
            f"{name}: largest extent {size:.4g} m is outside the plausible range "
            f"[{min_extent}, {max_extent}] m (units={units!r})",
            "bad_units",
        )
    return UnitResult(TriMesh(mesh.vertices * scale, mesh.faces), scale, note)


def decimate(mesh: TriMesh, target_faces: int) -> TriMesh:
    """Reduces a cleaned mesh to at most ``target_faces`` faces (no-op when it has no more).

    Quadric edge collapse; where that stalls above the target, vertex clustering first
    (:func:`stages.decompose.simplify.reduce_faces`).

    Args:
        mesh: cleaned mesh.
        target_faces: bound on the face count; 0 = off.
    """
    if target_faces <= 0 or len(mesh.faces) <= target_faces:
        return mesh
    return reduce_faces(mesh, target_faces, lambda m: clean_mesh(m, "decimated"))


def _is_closed(faces: np.ndarray) -> bool:
    edges = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    return bool(np.all(counts % 2 == 0))


def fill_holes(mesh: TriMesh) -> TriMesh | None:
    """Closes every boundary loop with a fan around the loop's centroid.

    Args:
        mesh: consistently wound mesh.

    Returns:
        The closed mesh, or None when the boundary is not a set of simple loops (non-manifold
        boundary vertices), in which case the caller falls back to the winding number.
    """
    directed = mesh.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)  # (3F, 2)
    undirected = np.sort(directed, axis=1)
    _, inverse, counts = np.unique(undirected, axis=0, return_inverse=True, return_counts=True)
    boundary = directed[counts[inverse.ravel()] == 1]  # (B, 2)
    if len(boundary) == 0:
        return mesh
    nxt: dict[int, int] = {}
    for a, b in boundary.tolist():
        if a in nxt:
            return None
        nxt[a] = b
    vertices, faces = [mesh.vertices], [mesh.faces]
    n = len(mesh.vertices)
    while nxt:
        start = next(iter(nxt))
        loop = [start]
        while True:
            b = nxt.pop(loop[-1], None)
            if b is None:
                return None
            if b == start:
                break
            loop.append(b)
        ring = np.array(loop)
        vertices.append(mesh.vertices[ring].mean(axis=0, keepdims=True))
        faces.append(np.stack([np.roll(ring, -1), ring, np.full(len(ring), n)], axis=1))
        n += 1
    return TriMesh(np.concatenate(vertices), np.concatenate(faces))


def winding_number(mesh: TriMesh, points: np.ndarray, pairs: int = 1_000_000) -> np.ndarray:
    """Generalized winding number of a triangle soup at query points.

    Sum over triangles of the signed solid angle (van Oosterom & Strackee 1983) / (4 pi).

    Args:
        mesh: triangle mesh, outward winding.
        points: (P, 3) query points [m].
        pairs: point-triangle pairs per vectorized block (bounds memory).

    Returns:
        (P,) winding numbers: ~1 inside, ~0 outside, ~1/2 across a hole.
    """
    tri = mesh.vertices[mesh.faces]  # (F, 3, 3)
    out = np.empty(len(points))
    chunk = max(1, pairs // len(tri))
    corners = [[tri[None, :, k, i] for i in range(3)] for k in range(3)]  # [k][axis] (1, F)
    for s in range(0, len(points), chunk):
        p = points[s : s + chunk, :, None]  # (p, 3, 1)
        (ax, ay, az), (bx, by, bz), (cx, cy, cz) = (
            [c[i] - p[:, i] for i in range(3)] for c in corners
        )
        la = np.sqrt(ax * ax + ay * ay + az * az)
        lb = np.sqrt(bx * bx + by * by + bz * bz)
        lc = np.sqrt(cx * cx + cy * cy + cz * cz)
        det = ax * (by * cz - bz * cy) + ay * (bz * cx - bx * cz) + az * (bx * cy - by * cx)
        den = (
            la * lb * lc
            + (ax * bx + ay * by + az * bz) * lc
            + (bx * cx + by * cy + bz * cz) * la
            + (cx * ax + cy * ay + cz * az) * lb
        )
        out[s : s + chunk] = np.arctan2(det, den).sum(axis=1) / (2 * np.pi)
    return out


def mass_properties(mesh: TriMesh, grid: int = 24, max_faces: int = 1000) -> MassProps:
    """Unit-density mass properties of the filled volume (method in the module docstring).

    Args:
        mesh: cleaned mesh in [m].
        grid: samples per axis of the winding-number grid (open meshes only).
        max_faces: open meshes are decimated to this many faces for the winding number.

    Returns:
        MassProps; volume may be ~0 for flat meshes (the caller rejects those).
    """
    closed = mesh if _is_closed(mesh.faces) else fill_holes(mesh)
    if closed is not None and _is_closed(closed.faces):
        tm = trimesh.Trimesh(closed.vertices, closed.faces, process=False)
        with np.errstate(invalid="ignore", divide="ignore"):  # zero volume is handled below
            mp = tm.mass_properties
        if mp.volume > 0:
            method = "closed" if closed is mesh else "hole_filled"
            return MassProps(
                float(mp.volume),
                np.asarray(mp.center_mass, float),
                np.asarray(mp.inertia, float),
                method,
            )
    probe = decimate(mesh, max_faces) if len(mesh.faces) > max_faces else mesh
    lo, hi = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
    step = (hi - lo) / grid
    axes = [lo[i] + (np.arange(grid) + 0.5) * step[i] for i in range(3)]
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    inside = pts[winding_number(probe, pts) > 0.5]  # (K, 3)
    cell = float(np.prod(step))
    volume = cell * len(inside)
    if len(inside) == 0:
        return MassProps(0.0, (lo + hi) / 2, np.zeros((3, 3)), "winding")
    com = inside.mean(axis=0)
    r = inside - com
    second = r.T @ r * cell  # (3, 3) second moments of the point cloud
    # Each cell's own inertia: box of size step, mass cell (density 1).
    cell_diag = (
        cell
        * np.array(
            [step[1] ** 2 + step[2] ** 2, step[0] ** 2 + step[2] ** 2, step[0] ** 2 + step[1] ** 2]
        )
        / 12.0
        * len(inside)
    )
    inertia = np.trace(second) * np.eye(3) - second + np.diag(cell_diag)
    return MassProps(volume, com, inertia, "winding")
