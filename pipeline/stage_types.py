"""What a stage's methods get and return: item results, shard outputs, the views of verified
upstream artifacts, the item and shard contexts, per-item seeds (re-exported by
:mod:`pipeline.registry`, where stages import them from)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any, NamedTuple

import numpy as np

__all__ = [
    "ItemContext",
    "ItemResult",
    "ShardContext",
    "ShardOutput",
    "UpstreamView",
    "item_rng",
    "item_seed",
]


class ItemResult(NamedTuple):
    """The outcome of one work item.

    Attributes:
        key: a stable name of the item (object id, sample index) used in events.
        accepted: False when the item was rejected (the reason says why).
        reason: why it was rejected (or an optional note when accepted).
        record: small JSON-ready facts about the item (go to the events log and summary).
        payload: anything picklable ``write_shard`` needs (arrays, rows).
    """

    key: str
    accepted: bool = True
    reason: str | None = None
    record: Mapping[str, Any] | None = None
    payload: Any = None


class ShardOutput(NamedTuple):
    """What ``write_shard`` reports for the manifest.

    Attributes:
        counts: record counts (part of the artifact id).
        summary: JSON-ready facts about the content (part of the artifact id: no wall-clock
            data, host names or run paths here).
        timings: JSON-ready wall-clock measurements (re-plan latency, training time): stored
            in the manifest's ``timings.stage``, outside the artifact id; see
            :meth:`Stage.timing_metrics`.
    """

    counts: Mapping[str, int]
    summary: Mapping[str, Any]
    timings: Mapping[str, Any] = MappingProxyType({})


def item_seed(base_seed: int, index: int) -> int:
    """A 63-bit seed for global item ``index``; independent of shard and worker counts."""
    state = np.random.SeedSequence([int(base_seed) & 0xFFFFFFFF, int(index)]).generate_state(2)
    return int((int(state[0]) << 31) ^ int(state[1])) & ((1 << 63) - 1)


def item_rng(base_seed: int, index: int) -> np.random.Generator:
    """The random generator for global item ``index`` (PCG64 over (base seed, index))."""
    return np.random.Generator(
        np.random.PCG64(np.random.SeedSequence([int(base_seed) & 0xFFFFFFFF, int(index)]))
    )


@dataclass(frozen=True)
class UpstreamView:
    """A verified upstream stage artifact as seen by a stage.

    Attributes:
        stage: the upstream stage's name.
        shard_dirs: its shard directories in shard order (each verified).
        manifests: the manifests of those shards.
        config: the upstream stage's validated config.
    """

    stage: str
    shard_dirs: tuple[Path, ...]
    manifests: tuple[Mapping[str, Any], ...]
    config: Any
    gathered: Path | None = None  # data/<stage>/gathered when the stage gathers, else None

    def glob(self, pattern: str) -> list[Path]:
        """All paths matching ``pattern`` inside the shards, in shard order then name order."""
        out: list[Path] = []
        for d in self.shard_dirs:
            out.extend(sorted(d.glob(pattern)))
        return out


@dataclass(frozen=True)
class ItemContext:
    """What a worker knows while processing one item."""

    stage: str
    cfg: Any
    index: int  # global item index
    seed: int  # per-item seed from (cfg.seed, index)
    out_dir: Path  # the shard's temporary directory: write files under it
    upstream: Mapping[str, UpstreamView]
    cache_dir: Path | None = None  # content-addressed cache for this stage, if any
    repo_root: Path = field(default_factory=Path.cwd)
    #: hash of the code that versions this stage's output (:meth:`Stage.code_dirs`): caches a
    #: stage keeps across runs key on it, so a code change never reuses a stale entry
    stage_code: str = ""

    def rng(self) -> np.random.Generator:
        """The item's random generator; the same for this item in any shard layout."""
        return item_rng(getattr(self.cfg, "seed", 0), self.index)

    def restore(self, key: str, dest: Path) -> bool:
        """Fills ``dest`` from the stage's content cache; False when ``key`` is not cached."""
        if self.cache_dir is None:
            return False
        from pipeline.artifacts import ContentCache

        return ContentCache(self.cache_dir).lookup(key, dest)

    def remember(self, key: str, src: Path) -> None:
        """Stores the finished directory ``src`` in the stage's content cache under ``key``."""
        if self.cache_dir is not None:
            from pipeline.artifacts import ContentCache

            ContentCache(self.cache_dir).store(key, src)


@dataclass(frozen=True)
class ShardContext:
    """What ``write_shard`` knows."""

    stage: str
    cfg: Any
    shard: int
    num_shards: int
    item_range: tuple[int, int]  # [start, stop) in the global item list
    out_dir: Path
    upstream: Mapping[str, UpstreamView]
    repo_root: Path = field(default_factory=Path.cwd)
