"""Object sources: the procedural catalog (assets/objects/catalog.yaml) and YCB roots."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any, NamedTuple

import yaml

from .config import DecomposeConfig
from .procedural import SHAPE_KINDS

__all__ = ["CATALOG_PATH", "ObjectSource", "list_sources", "load_catalog", "variant_id"]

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


def variant_id(object_id: str, scale: float) -> str:
    """Id of ``object_id`` at size factor ``scale``: ``'<id>_x<percent>'``."""
    return f"{object_id}_x{round(100 * scale)}"


def _with_variants(sources: list[ObjectSource], scales: tuple[float, ...]) -> list[ObjectSource]:
    """The sources, then their scaled variants (per scale in ``scales`` order, the objects in
    theirs). Appended, so the originals keep their decompose work items; later stages that
    order objects by id (contacts) interleave the variants, so their samples change."""
    ids = {s.object_id for s in sources}
    out = list(sources)
    for k in scales:
        for src in sources:
            vid = variant_id(src.object_id, k)
            if vid in ids:
                raise ValueError(
                    f"decompose.scales: variant id {vid!r} of {src.object_id!r} is already an "
                    "object id; rename that object or choose other scales"
                )
            out.append(src._replace(object_id=vid, scale=float(k), base_id=src.object_id))
    return out


def load_catalog(path: Path) -> list[dict[str, Any]]:
    """Reads and validates the procedural catalog.

    Raises:
        ValueError: missing file, bad schema, duplicate ids, unknown shapes, bad physical keys.
    """
    if not path.is_file():
        raise ValueError(f"procedural catalog {path} does not exist")
    doc = yaml.safe_load(path.read_text())
    if not isinstance(doc, dict) or not isinstance(doc.get("objects"), list):
        raise ValueError(f"{path}: expected a mapping with an 'objects' list")
    entries, seen = [], set()
    for i, entry in enumerate(doc["objects"]):
        where = f"{path}: objects[{i}]"
        if not isinstance(entry, dict) or not _ID.match(str(entry.get("id", ""))):
            raise ValueError(f"{where}: needs an 'id' of letters, digits, '_' or '-'")
        if entry["id"] in seen:
            raise ValueError(f"{where}: duplicate id {entry['id']!r}")
        seen.add(entry["id"])
        if entry.get("shape") not in SHAPE_KINDS:
            raise ValueError(f"{where}: shape {entry.get('shape')!r} invalid; valid: {SHAPE_KINDS}")
        if not isinstance(entry.get("dims"), dict):
            raise ValueError(f"{where}: needs a 'dims' mapping (metres)")
        for key in ("mass", "density", "friction"):
            if key in entry and not (isinstance(entry[key], int | float) and entry[key] > 0):
                raise ValueError(f"{where}: {key}={entry[key]!r} must be a positive number")
        if "mass" in entry and "density" in entry:
            raise ValueError(f"{where}: give either mass or density, not both")
        entries.append(entry)
    return entries


def _select(ids: list[str], wanted: tuple[str, ...], what: str) -> set[str]:
    unknown = [o for o in wanted if o not in ids]
    if unknown:
        raise ValueError(f"decompose.objects: unknown {what} ids {unknown}; valid: {ids}")
    return set(wanted) if wanted else set(ids)


def list_sources(cfg: DecomposeConfig, repo_root: Path) -> list[ObjectSource]:
    """Lists the objects the config selects, in a deterministic order.

    Procedural objects come in catalog order; YCB objects sorted by folder name; then their
    ``decompose.scales`` variants. A relative ``ycb_root`` is taken relative to
    ``repo_root``.

    Raises:
        ValueError: missing catalog or YCB root, a YCB root holding no scans, unknown ids, a
            variant id that is already an object's.
    """
    repo_root = Path(repo_root)
    if cfg.source == "procedural":
        entries = load_catalog(repo_root / CATALOG_PATH)
        keep = _select([e["id"] for e in entries], cfg.objects, "catalog")
        chosen = [ObjectSource(e["id"], "procedural", e) for e in entries if e["id"] in keep]
        return _with_variants(chosen, cfg.scales)
    root = Path(cfg.ycb_root)
    root = root if root.is_absolute() else repo_root / root
    if not root.is_dir():
        raise ValueError(f"decompose.ycb_root={cfg.ycb_root!r}: directory {root} does not exist")
    found = {}
    for d in sorted(root.iterdir()):
        mesh = d / cfg.ycb_mesh / "textured.obj"
        if d.is_dir() and _YCB_DIR.match(d.name) and mesh.is_file():
            found[d.name] = mesh
    if not found:
        raise ValueError(
            f"decompose.ycb_root={cfg.ycb_root!r}: no scans found (expected "
            f"<id>_<name>/{cfg.ycb_mesh}/textured.obj under {root})"
        )
    keep = _select(list(found), cfg.objects, "YCB")
    chosen = [ObjectSource(k, "ycb", str(p)) for k, p in found.items() if k in keep]
    return _with_variants(chosen, cfg.scales)
