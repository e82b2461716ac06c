"""Object sources: the procedural catalog (assets/objects/catalog.yaml) and YCB roots."""

from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path
from typing import Any, NamedTuple

import yaml

from pipeline.errors import ConfigError, InputError

from .config import DecomposeConfig
from .procedural import SHAPE_KINDS

__all__ = [
    "CATALOG_PATH",
    "ObjectSource",
    "list_sources",
    "load_catalog",
    "source_digest",
    "spec_json",
    "variant_id",
]

#: Catalog location relative to the repository root.
CATALOG_PATH = Path("assets/objects/catalog.yaml")

_YCB_DIR = re.compile(r"^\d{3}(-[a-z])?_[A-Za-z0-9_\-]+$")
_ID = re.compile(r"^[A-Za-z0-9_\-]+$")


class ObjectSource(NamedTuple):
    """One object to decompose."""

    object_id: str
    kind: str  # "procedural" or "ycb"
    path_or_spec: str | dict[str, Any]  # mesh file path (ycb) or catalog entry (procedural)
    scale: float = 1.0  # uniform size factor (decompose.scales)
    base_id: str = ""  # the object a scaled variant is made from ("": itself)
    #: sha256 of the mesh file's bytes (ycb) or of the catalog entry (procedural) when planned;
    #: '' when the file could not be read (the object is then rejected, not the run)
    sha256: str = ""
    #: name used in props and messages: '<folder>/<ycb_mesh>/textured.obj' relative to the YCB
    #: root (no absolute paths in outputs); '' = the path, or 'catalog:<object id>'
    name: str = ""


def spec_json(spec: dict[str, Any]) -> str:
    """Canonical JSON of a catalog entry (what a procedural object's identity hashes)."""
    return json.dumps(spec, sort_keys=True, separators=(",", ":"))


def source_digest(source: ObjectSource) -> str:
    """sha256 (hex) of what an object is made from: the mesh file's bytes or the catalog entry.

    Raises:
        OSError: the mesh file cannot be read.
    """
    if source.kind != "ycb":
        return hashlib.sha256(spec_json(source.path_or_spec).encode()).hexdigest()
    h = hashlib.sha256()
    with open(source.path_or_spec, "rb") as fh:
        while block := fh.read(1 << 20):
            h.update(block)
    return h.hexdigest()


def _planned(source: ObjectSource) -> ObjectSource:
    try:
        digest = source_digest(source)
    except OSError:
        digest = ""  # unreadable: decompose rejects this object with the reason
    return source._replace(sha256=digest)


def variant_id(object_id: str, scale: float) -> str:
    """Id of ``object_id`` at size factor ``scale``: ``'<id>_x<percent>'``."""
    return f"{object_id}_x{round(100 * scale)}"


def _with_variants(
    sources: list[ObjectSource], scales: tuple[float, ...], held_out: tuple[str, ...] = ()
) -> list[ObjectSource]:
    """The sources, then the scaled variants of those not ``held_out`` (per scale in
    ``scales`` order, the objects in theirs; a validation or test object has no copy: nobody
    trains on one). Appended, so the originals keep their decompose work items; later stages that
    order objects by id (contacts) interleave the variants, so their samples change."""
    ids = {s.object_id for s in sources}
    out = list(sources)
    for k in scales:
        for src in sources:
            if src.object_id in held_out:
                continue
            vid = variant_id(src.object_id, k)
            if vid in ids:
                raise ConfigError(
                    f"decompose.scales: variant id {vid!r} of {src.object_id!r} is already an "
                    "object id; rename that object or choose other scales"
                )
            out.append(src._replace(object_id=vid, scale=float(k), base_id=src.object_id))
    return out


def load_catalog(path: Path) -> list[dict[str, Any]]:
    """Reads and validates the procedural catalog.

    Raises:
        InputError: missing file, bad schema, duplicate ids, unknown shapes, bad physical keys.
    """
    if not path.is_file():
        raise InputError(f"procedural catalog {path} does not exist")
    try:
        doc = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise InputError(f"{path}: not valid YAML ({str(exc).splitlines()[0]})") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("objects"), list):
        raise InputError(f"{path}: expected a mapping with an 'objects' list")
    entries, seen = [], set()
    for i, entry in enumerate(doc["objects"]):
        where = f"{path}: objects[{i}]"
        if not isinstance(entry, dict) or not _ID.match(str(entry.get("id", ""))):
            raise InputError(f"{where}: needs an 'id' of letters, digits, '_' or '-'")
        if entry["id"] in seen:
            raise InputError(f"{where}: duplicate id {entry['id']!r}")
        seen.add(entry["id"])
        if entry.get("shape") not in SHAPE_KINDS:
            raise InputError(f"{where}: shape {entry.get('shape')!r} invalid; valid: {SHAPE_KINDS}")
        if not isinstance(entry.get("dims"), dict):
            raise InputError(f"{where}: needs a 'dims' mapping (metres)")
        for key in ("mass", "density", "friction"):
            if key in entry and not (isinstance(entry[key], int | float) and entry[key] > 0):
                raise InputError(f"{where}: {key}={entry[key]!r} must be a positive number")
        if "mass" in entry and "density" in entry:
            raise InputError(f"{where}: give either mass or density, not both")
        entries.append(entry)
    return entries


def _select(ids: list[str], wanted: tuple[str, ...], what: str, where: str) -> set[str]:
    unknown = [o for o in wanted if o not in ids]
    if unknown:
        shown = ", ".join(ids[:_SHOW])
        more = f", ... ({len(ids)} in all; {where})" if len(ids) > _SHOW else ""
        raise ConfigError(
            f"decompose.objects: unknown {what} id{'s' if len(unknown) > 1 else ''} "
            f"{', '.join(map(repr, unknown))}; the {len(ids)} valid ids: {shown}{more}"
        )
    return set(wanted) if wanted else set(ids)


#: How many valid ids an unknown-id message lists before pointing at where to find the rest.
_SHOW = 20


def list_sources(cfg: DecomposeConfig, repo_root: Path) -> list[ObjectSource]:
    """Lists the objects the config selects, in a deterministic order.

    Procedural objects come in catalog order; YCB objects sorted by folder name; then their
    ``decompose.scales`` variants. A relative ``ycb_root`` is taken relative to
    ``repo_root``.

    Every source carries the sha256 of what it is made from (``ObjectSource.sha256``).

    Raises:
        ConfigError: a missing YCB root or one holding no scans, unknown ids, a variant id
            that is already an object's (one line naming the value and what is valid).
        InputError: a missing or invalid procedural catalog.
    """
    repo_root = Path(repo_root)
    if cfg.source == "procedural":
        path = repo_root / CATALOG_PATH
        entries = load_catalog(path)
        keep = _select([e["id"] for e in entries], cfg.objects, "catalog", f"see {path}")
        chosen = [ObjectSource(e["id"], "procedural", e) for e in entries if e["id"] in keep]
        return [_planned(s) for s in _with_variants(chosen, cfg.scales, cfg.split.held_out)]
    root = Path(cfg.ycb_root)
    root = root if root.is_absolute() else repo_root / root
    if not root.is_dir():
        raise ConfigError(
            f"decompose.ycb_root={cfg.ycb_root!r}: directory {root} does not exist; set it to "
            f"a YCB root holding <id>_<name>/{cfg.ycb_mesh}/textured.obj"
        )
    found = {}
    for d in sorted(root.iterdir()):
        mesh = d / cfg.ycb_mesh / "textured.obj"
        if d.is_dir() and _YCB_DIR.match(d.name) and mesh.is_file():
            found[d.name] = mesh
    if not found:
        raise ConfigError(
            f"decompose.ycb_root={cfg.ycb_root!r}: no scans found (expected "
            f"<id>_<name>/{cfg.ycb_mesh}/textured.obj under {root})"
        )
    keep = _select(list(found), cfg.objects, "YCB", f"list them with `ls {root}`")
    chosen = [
        ObjectSource(k, "ycb", str(p), name=f"{k}/{cfg.ycb_mesh}/textured.obj")
        for k, p in found.items()
        if k in keep
    ]
    return [_planned(s) for s in _with_variants(chosen, cfg.scales, cfg.split.held_out)]
