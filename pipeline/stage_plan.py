"""What one invocation of a stage is (:class:`RunSpec`) and what all its shards share
(:class:`_StagePlan`): plain data, shared by the runner and the shard-item loop."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pipeline.registry import Stage, UpstreamView

__all__ = ["RunSpec"]


@dataclass(frozen=True)
class RunSpec:
    """One invocation of a stage.

    Attributes:
        stage: registered stage name.
        sections: raw params per section (profile and overrides applied).
        data_root: where ``<stage>/`` artifacts live.
        repo_root: the project root (assets, code).
        shard: run only this shard (None: all).
        num_shards: override of the stage's ``num_shards`` param.
        force: recompute shards whose manifest verifies.
        metrics_dir: where ``<stage>.json`` metrics go after a full run (None: not written).
    """

    stage: str
    sections: Mapping[str, Mapping[str, Any]]
    data_root: Path
    repo_root: Path
    shard: int | None = None
    num_shards: int | None = None
    force: bool = False
    metrics_dir: Path | None = None


@dataclass(frozen=True)
class _StagePlan:
    """What every shard of one invocation shares (picklable: whole shards may run in workers).

    Attributes:
        stage, cfg: the stage instance and its validated config.
        configs: the validated configs of the stage and its upstream closure.
        own_hash: the stage's params hash.
        upstream: verified views of the input stages' artifacts; up_ids: their artifact ids.
        items: the global, ordered work items; n_shards: how many shards they are cut into.
        spec: the invocation.
    """

    stage: Stage
    cfg: Any
    configs: Mapping[str, Any]
    own_hash: str
    upstream: Mapping[str, UpstreamView]
    up_ids: list[dict[str, Any]]
    items: list[Any]
    n_shards: int
    spec: RunSpec
