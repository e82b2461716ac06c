"""Loading validated configs and verified upstream artifacts (shared by runner, gather, inspect)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from pipeline import artifacts
from pipeline.config import build_config, params_hash
from pipeline.errors import ArtifactError
from pipeline.registry import Stage, UpstreamView, get_config, upstream_closure

__all__ = [
    "GATHERED",
    "load_configs",
    "stage_params_hash",
    "num_shards_of",
    "load_upstream",
    "stage_instance",
]

GATHERED = "gathered"


def load_configs(sections: Mapping[str, Mapping[str, Any]], names: Sequence[str]) -> dict[str, Any]:
    """Validated configs for the named stages (missing sections take every default). Only
    the config classes are imported (:func:`~pipeline.registry.get_config`), not the stages'
    own code: validating every section before a run costs no other stage's libraries."""
    return {name: build_config(get_config(name), sections.get(name), name) for name in names}


def stage_params_hash(name: str, configs: Mapping[str, Any]) -> str:
    """Hash of a stage's own section and all its upstream sections."""
    return params_hash({n: configs[n] for n in upstream_closure(name)})


def num_shards_of(cfg: Any) -> int:
    return int(getattr(cfg, "num_shards", 1))


def load_upstream(
    name: str, cfg: Any, data_root: Path, expected_hash: str, check_gathered: bool = True
) -> UpstreamView:
    """Verifies and returns an upstream stage's artifact; refuses stale or partial ones."""
    root = data_root / name
    n = num_shards_of(cfg)
    dirs, manifests = [], []
    for k in range(n):
        d = root / artifacts.shard_dir_name(k)
        if not d.exists():
            raise ArtifactError(
                f"{d}: upstream artifact missing; run `python -m pipeline.stage {name}` first"
            )
        m = artifacts.verify_shard(d)
        if m["shard"]["count"] != n:
            raise ArtifactError(
                f"{d / artifacts.MANIFEST}: made with {m['shard']['count']} shards, "
                f"params say {n}; "
                f"rerun `python -m pipeline.stage {name}`"
            )
        if m["params_hash"] != expected_hash:
            raise ArtifactError(
                f"{d / artifacts.MANIFEST}: made with other parameters than params.yaml now has; "
                f"rerun `python -m pipeline.stage {name}`"
            )
        dirs.append(d)
        manifests.append(m)
    gathered = root / GATHERED
    if not (check_gathered and gathered.exists()):
        return UpstreamView(name, tuple(dirs), tuple(manifests), cfg)
    g = artifacts.verify_shard(gathered)
    if [u["artifact_id"] for u in g.get("upstream", [])] != [m["artifact_id"] for m in manifests]:
        raise ArtifactError(
            f"{gathered / artifacts.MANIFEST}: gathered from other shards than those present; "
            f"rerun `python -m pipeline.stage {name} --gather`"
        )
    return UpstreamView(name, tuple(dirs), tuple(manifests), cfg, gathered)


_INSTANCES: dict[type, Stage] = {}


def stage_instance(cls: type[Stage]) -> Stage:
    if cls not in _INSTANCES:
        _INSTANCES[cls] = cls()
    return _INSTANCES[cls]
