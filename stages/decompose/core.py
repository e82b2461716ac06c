"""One object through the decompose stage: mesh -> hulls -> MJCF -> self-check -> props."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import shutil
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np

from .adaptive import AdaptiveResult, adaptive_hulls
from .config import SHAPE_FIELDS, DecomposeConfig
from .convex import decompose_convex, hull_union_volume
from .mesh import (
    MassProps,
    MeshError,
    UnitResult,
    check_units,
    clean_mesh,
    decimate,
    load_mesh,
    mass_properties,
)
from .mjcf import hull_name, self_check, write_obj, write_object_mjcf
from .procedural import TriMesh, generate
from .simplify import cluster_to
from .sources import ObjectSource, source_digest

__all__ = [
    "CODE_VERSION",
    "SelfCheckError",
    "decompose_object",
    "load_object_mesh",
    "object_digest",
    "source_key",
]

#: Bump when a code change alters the files decompose_object writes (invalidates caches).
CODE_VERSION = "decompose-8"

_PARTIAL = ".partial"

#: A mesh over visual_faces is first vertex-clustered to at most this many times that many
#: faces before cleaning (cleaning a 2M-face scan with trimesh alone needs ~600 MB).
_PRE_CLUSTER = 4


class SelfCheckError(MeshError):
    """The produced MJCF failed the drop-on-a-plane self-check."""

    def __init__(self, message: str, reason: str = "self_check_failed"):
        super().__init__(message, reason)


def _name(source: ObjectSource) -> str:
    if source.name:
        return source.name
    return str(source.path_or_spec) if source.kind == "ycb" else f"catalog:{source.object_id}"


def object_digest(source: ObjectSource) -> str:
    """sha256 of what the object is made from now; a mesh file's is checked against the
    planned one (the catalog entry travels inside the item, so it cannot change underfoot).

    Raises:
        MeshError: the mesh file cannot be read, or it changed since the run was planned.
    """
    try:
        digest = source_digest(source)
    except OSError as exc:
        raise MeshError(
            f"{_name(source)}: cannot read mesh file ({exc.strerror})", "unreadable_mesh"
        ) from None
    if source.kind == "ycb" and source.sha256 and digest != source.sha256:
        raise MeshError(
            f"{_name(source)}: mesh file changed while the run was going on; rerun",
            "source_changed",
        )
    return digest


def source_key(source: ObjectSource, cfg: DecomposeConfig) -> str:
    """Cache key of one object: sha256 over the code version, the object id and scale, the
    sha256 of the mesh content (or the procedural spec) and every config field that shapes
    the output (not the selection fields).

    Raises:
        MeshError: the mesh file cannot be read or changed since planning.
    """
    h = hashlib.sha256()
    h.update(f"{CODE_VERSION}\0{source.kind}\0{source.object_id}\0".encode())
    h.update(f"scale={source.scale!r}\0source={object_digest(source)}\0".encode())
    params = {f: getattr(cfg, f) for f in SHAPE_FIELDS}
    h.update(json.dumps(params, sort_keys=True).encode())
    return h.hexdigest()


def _physical(source: ObjectSource, cfg: DecomposeConfig, volume: float) -> tuple[float, float]:
    """Returns (mass [kg], friction) from the catalog entry, else from the config.

    ``volume`` is the (scaled) object's; a given mass is scaled with the cube of the object's
    scale, so a scaled variant keeps the density of the original.
    """
    spec = source.path_or_spec if source.kind == "procedural" else {}
    friction = float(spec.get("friction", cfg.friction))
    cube = source.scale**3
    if "mass" in spec:
        return float(spec["mass"]) * cube, friction
    if "density" in spec:
        return float(spec["density"]) * volume, friction
    return (cfg.mass * cube if cfg.mass > 0 else cfg.density * volume), friction


def _load(source: ObjectSource, visual_faces: int) -> tuple[TriMesh, str, int]:
    """(cleaned mesh of at most ``visual_faces`` faces, its name, the source's face count)."""
    name = _name(source)
    if source.kind == "ycb":
        raw = load_mesh(source.path_or_spec, name)
    else:
        try:
            raw = generate(source.path_or_spec["shape"], source.path_or_spec["dims"])
        except ValueError as exc:
            raise MeshError(f"{name}: {exc}", "bad_mesh") from None
    n_faces = len(raw.faces)
    if n_faces <= visual_faces:
        return clean_mesh(raw, name), name, n_faces
    # huge scan: cluster before cleaning (memory), then decimate to the visual bound
    mesh = clean_mesh(cluster_to(raw, _PRE_CLUSTER * visual_faces), name)
    del raw
    return decimate(mesh, visual_faces), name, n_faces


def load_object_mesh(source: ObjectSource, cfg: DecomposeConfig) -> TriMesh:
    """The object's mesh as decompose_object sees it: loaded, cleaned, bounded to
    ``visual_faces`` faces, unit-checked, in [m].

    Raises:
        MeshError: bad input mesh.
    """
    mesh, name, _ = _load(source, cfg.visual_faces)
    mesh = check_units(mesh, cfg.units, cfg.min_extent, cfg.max_extent, name).mesh
    return _scaled(mesh, source.scale)


def _scaled(mesh: TriMesh, scale: float) -> TriMesh:
    return mesh if scale == 1.0 else TriMesh(mesh.vertices * scale, mesh.faces)


class _Prepared(NamedTuple):
    """An object's mesh ready for decomposition (body frame) and what props say about it."""

    mesh: TriMesh  # cleaned, unit-checked, scaled, origin at the bbox centre [m]
    name: str
    digest: str
    source_faces: int
    units: UnitResult
    centre: np.ndarray
    extents: np.ndarray
    mass_props: MassProps


def _prepare(source: ObjectSource, cfg: DecomposeConfig) -> _Prepared:
    """Loads, cleans, unit-checks, scales and centres the mesh and takes its filled volume.

    Raises:
        MeshError: bad input mesh, no filled volume.
    """
    digest = object_digest(source)
    mesh, name, source_faces = _load(source, cfg.visual_faces)
    units = check_units(mesh, cfg.units, cfg.min_extent, cfg.max_extent, name)
    mesh = _scaled(units.mesh, source.scale)
    lo, hi = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
    centre = (lo + hi) / 2
    mesh = TriMesh(mesh.vertices - centre, mesh.faces)  # body origin = bbox centre
    extents = hi - lo
    try:
        mp = mass_properties(mesh, grid=cfg.fill_grid)
    except MeshError:
        raise
    except (ValueError, FloatingPointError, MemoryError) as exc:  # numpy/trimesh on a bad mesh
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise MeshError(f"{name}: no filled volume ({msg})", "degenerate_mesh") from None
    if not mp.volume > 1e-6 * float(np.prod(np.maximum(extents, 1e-9))):
        raise MeshError(
            f"{name}: zero filled volume ({mp.volume:.3g} m^3; flat or open surface), need a solid",
            "degenerate_mesh",
        )
    return _Prepared(mesh, name, digest, source_faces, units, centre, extents, mp)


def _decompose(mesh: TriMesh, coarse: TriMesh, cfg: DecomposeConfig, name: str) -> AdaptiveResult:
    """CoACD hulls of the fixed pipeline, refined by the adaptive budget where out of bound.

    Raises:
        MeshError: CoACD failed or produced no hull.
    """
    try:
        hulls, parts = decompose_convex(coarse, cfg)
        if not hulls:
            raise MeshError(f"{name}: CoACD produced no non-degenerate convex hull", "coacd_failed")
        result = adaptive_hulls(mesh, coarse, cfg, (hulls, parts))
    except MeshError:
        raise
    except Exception as exc:  # CoACD raises RuntimeError (and others) on meshes it cannot take
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise MeshError(f"{name}: CoACD failed ({msg})", "coacd_failed") from None
    if not result.hulls:
        raise MeshError(f"{name}: CoACD produced no non-degenerate convex hull", "coacd_failed")
    return result


def decompose_object(
    source: ObjectSource,
    cfg: DecomposeConfig,
    out_dir: Path,
    timings: dict[str, float] | None = None,
) -> dict:
    """Decomposes one object and writes object.xml, visual.obj, hull_*.obj and props.json.

    Files are written to ``out_dir/.partial`` and moved into ``out_dir`` only after the
    self-check passed; on any error nothing is left in ``out_dir``. The files depend on the
    source's content, the config and the code only (no clock, no absolute path).

    Args:
        source: the object (from list_sources).
        cfg: decompose config.
        out_dir: existing, empty directory.
        timings: if given, filled with the wall-clock seconds of each step and "total"
            (kept out of the files: they are not part of the object's content).

    Returns:
        The props dict (also written as props.json), including "self_check", "fidelity"
        and "source_sha256".

    Raises:
        MeshError: bad input mesh, CoACD failure (one line naming the file and the problem;
            ``reason`` says which kind).
        SelfCheckError: the produced MJCF does not compile or does not settle on a plane.
    """
    t0 = time.perf_counter()
    timings = {} if timings is None else timings

    def lap(name: str, since: float) -> float:
        now = time.perf_counter()
        timings[name] = round(now - since, 4)
        return now

    prep = _prepare(source, cfg)
    t = lap("prepare", t0)
    coarse = decimate(prep.mesh, cfg.decimate_faces)
    t = lap("decimate", t)
    result = _decompose(prep.mesh, coarse, cfg, prep.name)
    t = lap("coacd", t)
    phys = _physics(source, cfg, prep.mass_props, result)
    t = lap("hull_volume", t)

    out_dir = Path(out_dir)
    partial = out_dir / _PARTIAL
    partial.mkdir()
    try:
        xml = _write_object(partial, source, prep, result, phys)
        check = self_check(xml, cfg.settle_time, cfg.timestep, cfg.sink_tolerance, cfg.settle_speed)
        t = lap("self_check", t)
        if not check.ok:
            raise SelfCheckError(f"{prep.name}: self-check failed: {check.reason}")
        props = _props(source, cfg, prep, len(coarse.faces), result, phys, check.as_dict())
        (partial / "props.json").write_text(json.dumps(props, indent=2, sort_keys=True) + "\n")
        for f in sorted(partial.iterdir()):
            f.rename(out_dir / f.name)
    finally:
        shutil.rmtree(partial, ignore_errors=True)
    timings["total"] = round(time.perf_counter() - t0, 4)
    return props


class _Physics(NamedTuple):
    """The object's physical properties and hull volumes (SI units)."""

    mass: float  # [kg]
    friction: float
    density: float  # [kg/m^3]
    inertia: np.ndarray  # (3, 3) about the centre of mass [kg m^2]
    hull_volume: float  # union volume of the hulls [m^3]
    parts_volume: float  # union volume of CoACD's own hulls [m^3]


def _physics(
    source: ObjectSource, cfg: DecomposeConfig, mp: MassProps, result: AdaptiveResult
) -> _Physics:
    mass, friction = _physical(source, cfg, mp.volume)
    density = mass / mp.volume
    return _Physics(
        mass,
        friction,
        density,
        mp.inertia * density,
        hull_union_volume(result.hulls),
        hull_union_volume(result.parts),
    )


def _write_object(
    partial: Path, source: ObjectSource, prep: _Prepared, result: AdaptiveResult, phys: _Physics
) -> Path:
    """Writes visual.obj, the hulls and object.xml into ``partial``; returns the MJCF path."""
    write_obj(partial / "visual.obj", prep.mesh)
    for i, hull in enumerate(result.hulls):
        write_obj(partial / f"{hull_name(i)}.obj", hull)
    mp = prep.mass_props
    return write_object_mjcf(
        partial, source.object_id, len(result.hulls), phys.mass, mp.com, phys.inertia, phys.friction
    )


def _props(
    source: ObjectSource,
    cfg: DecomposeConfig,
    prep: _Prepared,
    faces_decimated: int,
    result: AdaptiveResult,
    phys: _Physics,
    check: dict,
) -> dict:
    """The object's props.json content."""
    mp, inertia = prep.mass_props, phys.inertia
    props = {
        "object_id": source.object_id,
        "base_id": source.base_id or source.object_id,
        "scale": source.scale,
        "source": source.kind if source.kind == "ycb" else "procedural",
        "mesh": prep.name,
        "extents": [float(x) for x in prep.extents],
        "volume": mp.volume,
        "volume_method": mp.method,
        "hull_volume": phys.hull_volume,
        "volume_error": abs(phys.hull_volume - mp.volume) / mp.volume,
        "mass": phys.mass,
        "density": phys.density,
        "com": [float(x) for x in mp.com],
        "inertia": [
            float(inertia[i, j]) for i, j in ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))
        ],
        "friction": phys.friction,
        "hull_count": len(result.hulls),
        # CoACD's own hulls before merge_by_volume: where the volume error comes from
        "coacd_parts": len(result.parts),
        "coacd_parts_volume_error": abs(phys.parts_volume - mp.volume) / mp.volume,
        "fidelity": {
            **result.fidelity.as_dict(),
            "within": result.fidelity.within(cfg.fidelity_p95, cfg.fidelity_max),
            "rounds": result.rounds,
            "threshold": result.threshold,
        },
        "faces": len(prep.mesh.faces),
        "faces_decimated": faces_decimated,
        "unit_scale": prep.units.scale,
        "unit_note": prep.units.note,
        "bbox_centre_in_source": [float(x) for x in prep.centre],
        "coacd": {f: getattr(cfg, f) for f in _COACD_FIELDS},
        "self_check": check,
        "source_sha256": prep.digest,
    }
    if prep.source_faces != len(prep.mesh.faces) and prep.source_faces > cfg.visual_faces:
        props["source_faces"] = prep.source_faces  # reduced to visual_faces
    return props


_COACD_FIELDS = tuple(
    f.name
    for f in dataclasses.fields(DecomposeConfig)
    if f.name
    in (
        "threshold",
        "max_convex_hull",
        "merge",
        "preprocess_mode",
        "preprocess_resolution",
        "resolution",
        "mcts_nodes",
        "mcts_iterations",
        "mcts_max_depth",
        "max_ch_vertex",
        "seed",
        "decimate_faces",
        "fidelity_p95",
        "fidelity_max",
        "hull_cap",
        "min_threshold",
        "refine_mcts_iterations",
        "threshold_step",
    )
)
