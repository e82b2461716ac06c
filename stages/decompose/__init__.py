"""Decompose stage: object meshes -> simulation-ready MuJoCo objects (CoACD convex hulls).

Pure functions; the pipeline framework does sharding, caching and manifests:

    sources = list_sources(cfg, repo_root)
    key = source_key(source, cfg)          # cache key (mesh content + shaping params)
    props = decompose_object(source, cfg, out_dir)
"""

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
