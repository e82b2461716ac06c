"""Decompose stage: object meshes -> simulation-ready MuJoCo objects (CoACD convex hulls).

Pure functions; the pipeline framework does sharding, caching and manifests:

    sources = list_sources(cfg, repo_root)
    key = source_key(source, cfg)          # cache key (mesh content + shaping params)
    props = decompose_object(source, cfg, out_dir)

The names below are imported when first used (``from stages.decompose import
decompose_object`` works as before), so importing a light submodule (``config``, ``split``,
``reader``) imports neither trimesh nor CoACD.
"""

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .config import SHAPE_FIELDS, DecomposeConfig
    from .core import CODE_VERSION, SelfCheckError, decompose_object, source_key
    from .mesh import MeshError
    from .sources import CATALOG_PATH, ObjectSource, list_sources

__all__ = [
    "CATALOG_PATH",
    "CODE_VERSION",
    "SHAPE_FIELDS",
    "DecomposeConfig",
    "MeshError",
    "ObjectSource",
    "SelfCheckError",
    "decompose_object",
    "list_sources",
    "source_key",
]

_EXPORTS = {
    "config": ("SHAPE_FIELDS", "DecomposeConfig"),
    "core": ("CODE_VERSION", "SelfCheckError", "decompose_object", "source_key"),
    "mesh": ("MeshError",),
    "sources": ("CATALOG_PATH", "ObjectSource", "list_sources"),
}
"""The names of ``__all__`` by submodule, in the order the package imported them eagerly."""


def __getattr__(name: str) -> Any:
    """The first use of any name of ``__all__`` imports every submodule above (in order), as
    importing the package did."""
    if name not in __all__:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    for module, names in _EXPORTS.items():
        mod = importlib.import_module(f"{__name__}.{module}")
        globals().update({n: getattr(mod, n) for n in names})
    return globals()[name]
