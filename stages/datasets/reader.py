"""Zero-copy reader of LeRobot v3.0 episode datasets written by ``write_episodes``.

Reading memory-maps the Parquet files and returns numpy views of the Arrow buffers (zero-copy
for numeric features of a single root). Several roots (e.g. every shard of a stage) read as one
dataset: their episodes and frames follow each other, and ``episode_index`` / ``index`` /
``dataset_from_index`` / ``dataset_to_index`` count on across roots.
"""

from __future__ import annotations

import json
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from stages.datasets.lerobot import (
    CODEBASE_VERSION,
    DATA_PATH,
    DEFAULT_FEATURES,
    EPISODES_PATH,
    INFO_PATH,
    DatasetError,
    Feature,
)

__all__ = ["EpisodeDataset"]

_FRAME_COUNTERS = ("index",)  # per-frame columns that count frames across roots
_EPISODE_COUNTERS = ("episode_index",)  # columns that count episodes across roots
_EPISODE_FRAME_COUNTERS = ("dataset_from_index", "dataset_to_index")


def _read(path: Path, columns: list[str] | None = None) -> pa.Table:
    if not path.is_file():
        raise DatasetError(f"{path}: missing dataset file")
    return pq.read_table(path, columns=columns, memory_map=True)


def _to_numpy(col: pa.ChunkedArray, feat: Feature) -> np.ndarray:
    arr = col.combine_chunks() if col.num_chunks != 1 else col.chunk(0)
    if feat.scalar:
        return arr.to_numpy(zero_copy_only=True)
    for _ in feat.shape:
        arr = arr.flatten()  # a slice of the child buffer: no copy
    return arr.to_numpy(zero_copy_only=True).reshape((-1, *feat.shape))


class EpisodeDataset:
    """Reads one or more dataset roots (e.g. every shard of a stage) as one dataset.

    Args:
        roots: dataset root directories, in order.
    """

    def __init__(self, roots: Sequence[Path]):
        self.roots = [Path(r) for r in roots]
        if not self.roots:
            raise DatasetError("no dataset roots given")
        infos = []
        for r in self.roots:
            path = r / INFO_PATH
            if not path.is_file():
                raise DatasetError(f"{path}: missing dataset info")
            info = json.loads(path.read_text())
            if info.get("codebase_version") != CODEBASE_VERSION:
                raise DatasetError(
                    f"{path}: codebase version {info.get('codebase_version')!r} is not "
                    f"{CODEBASE_VERSION!r} (LeRobot v3.0); rewrite the dataset with this code"
                )
            infos.append(info)
        self.info = infos[0]
        for r, info in zip(self.roots, infos, strict=True):
            if info["features"] != self.info["features"]:
                raise DatasetError(f"{r}: features differ from {self.roots[0]}")
        specs = {k: Feature.from_json(v) for k, v in self.info["features"].items()}
        self._columns = specs
        self.features = {k: f for k, f in specs.items() if k not in DEFAULT_FEATURES}
        data_file = DATA_PATH.format(chunk_index=0, file_index=0)
        self._tables = [_read(r / data_file) for r in self.roots]
        self._episodes = []
        for r in self.roots:
            path = r / EPISODES_PATH.format(chunk_index=0, file_index=0)
            names = pq.read_schema(path).names if path.is_file() else []
            self._episodes.append(_read(path, [c for c in names if not c.startswith("stats/")]))
        self._frame_offsets = np.cumsum([0] + [t.num_rows for t in self._tables])
        self._episode_offsets = np.cumsum([0] + [t.num_rows for t in self._episodes])
        self.fps = float(self.info["fps"])

    @property
    def num_episodes(self) -> int:
        return int(self._episode_offsets[-1])

    @property
    def num_frames(self) -> int:
        return int(self._frame_offsets[-1])

    def episodes(self) -> dict[str, np.ndarray]:
        """Episode metadata columns over all roots (numpy arrays; strings and lists as object
        arrays), without the per-episode ``stats/`` columns."""
        out: dict[str, list[np.ndarray]] = {}
        for i, table in enumerate(self._episodes):
            for name in table.column_names:
                col = table.column(name).to_numpy()
                if name in _EPISODE_COUNTERS:
                    col = col + self._episode_offsets[i]
                elif name in _EPISODE_FRAME_COUNTERS:
                    col = col + self._frame_offsets[i]
                out.setdefault(name, []).append(col)
        return {k: v[0] if len(v) == 1 else np.concatenate(v) for k, v in out.items()}

    @property
    def episode_ends(self) -> np.ndarray:
        """Exclusive end frame of each episode in the flat frame arrays."""
        return np.cumsum(self.episodes()["length"])

    def frames(self, name: str) -> np.ndarray:
        """All frames of a feature or LeRobot column (index, episode_index, frame_index,
        timestamp, task_index): (N, *shape), per-frame scalars (N,).

        Zero-copy when the dataset has a single root; concatenated otherwise.
        """
        if name not in self._columns:
            raise DatasetError(f"unknown feature '{name}'; features: {', '.join(self._columns)}")
        feat = self._columns[name]
        parts = [_to_numpy(t.column(name), feat) for t in self._tables]
        if len(parts) == 1:
            return parts[0]
        if name in _FRAME_COUNTERS:
            parts = [p + o for p, o in zip(parts, self._frame_offsets, strict=False)]
        elif name in _EPISODE_COUNTERS:
            parts = [p + o for p, o in zip(parts, self._episode_offsets, strict=False)]
        return np.concatenate(parts)

    def episode(self, i: int) -> dict[str, np.ndarray]:
        """Every feature of episode ``i`` (position in storage order)."""
        ends = self.episode_ends
        if not 0 <= i < len(ends):
            raise DatasetError(f"episode {i} out of range; the dataset has {len(ends)} episodes")
        start = 0 if i == 0 else int(ends[i - 1])
        return {name: self.frames(name)[start : ends[i]] for name in self.features}

    def __iter__(self) -> Iterator[dict[str, np.ndarray]]:
        arrays = {name: self.frames(name) for name in self.features}
        start = 0
        for end in self.episode_ends:
            yield {name: a[start:end] for name, a in arrays.items()}
            start = int(end)
