"""Episode datasets in a LeRobot-v3-like layout: Parquet frames, episode table, ``info.json``.

Layout under a root directory (one per shard)::

    meta/info.json                           features (dtype, shape, names), fps, totals, paths
    meta/episodes/chunk-000/file-000.parquet one row per episode (index, length, range, metadata)
    data/chunk-000/file-000.parquet          one row per frame; vectors as fixed-size lists

Frames of one episode are contiguous; ``episode_ends`` (exclusive frame index where each episode
ends) indexes the flat frame arrays. Reading back memory-maps the Parquet files and returns numpy
views of the Arrow buffers (zero-copy for numeric features).
"""

from __future__ import annotations

import json
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

__all__ = ["Feature", "CODEBASE_VERSION", "write_episodes", "EpisodeDataset", "DatasetError"]

CODEBASE_VERSION = "v3.0-dexforge1"
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"


class DatasetError(ValueError):
    """A dataset that is malformed or does not match its info.json."""


@dataclass(frozen=True)
class Feature:
    """One per-frame feature: numpy dtype name, per-frame shape, optional axis names."""

    dtype: str
    shape: tuple[int, ...]
    names: tuple[str, ...] | None = None

    def arrow_type(self) -> pa.DataType:
        t = pa.from_numpy_dtype(np.dtype(self.dtype))
        for n in reversed(self.shape):
            t = pa.list_(t, n)
        return t

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"dtype": self.dtype, "shape": list(self.shape)}
        if self.names is not None:
            out["names"] = list(self.names)
        return out


def _column(values: np.ndarray, feature: Feature, name: str) -> pa.Array:
    arr = np.ascontiguousarray(values, dtype=np.dtype(feature.dtype))
    if arr.shape[1:] != feature.shape:
        raise DatasetError(f"feature '{name}': per-frame shape {arr.shape[1:]} != {feature.shape}")
    flat = pa.array(arr.reshape(-1))
    for n in reversed(feature.shape):
        flat = pa.FixedSizeListArray.from_arrays(flat, n)
    return flat


def write_episodes(
    root: Path,
    features: Mapping[str, Feature],
    frames: Mapping[str, np.ndarray],
    episode_lengths: Sequence[int],
    episodes: Mapping[str, Sequence[Any]],
    fps: float,
    extra_info: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Writes one dataset (a single chunk/file pair, as one shard holds).

    Args:
        root: output directory (created).
        features: per-frame feature specs.
        frames: name -> (n_frames, *shape) array for every feature.
        episode_lengths: frames per episode, in storage order.
        episodes: per-episode metadata columns (each of length n_episodes); must hold
            ``episode_index`` (a stable id, unique across shards).
        fps: frames per second of the stored data.
        extra_info: more keys for info.json.

    Returns:
        The info.json content.
    """
    lengths = np.asarray(episode_lengths, dtype=np.int64)
    n = int(lengths.sum())
    if set(frames) != set(features):
        raise DatasetError(f"frames {sorted(frames)} do not match features {sorted(features)}")
    if "episode_index" not in episodes:
        raise DatasetError("episodes need an 'episode_index' column")
    ends = np.cumsum(lengths)
    episode_of_frame = np.repeat(np.asarray(episodes["episode_index"], dtype=np.int64), lengths)
    frame_index = np.concatenate([np.arange(k) for k in lengths]) if n else np.zeros(0, np.int64)
    cols = {
        "episode_index": pa.array(episode_of_frame),
        "frame_index": pa.array(frame_index.astype(np.int64)),
        "timestamp": pa.array((frame_index / fps).astype(np.float32)),
    }
    for name, feat in features.items():
        if len(frames[name]) != n:
            raise DatasetError(f"feature '{name}' has {len(frames[name])} frames, expected {n}")
        cols[name] = _column(frames[name], feat, name)
    root = Path(root)
    data_path = root / DATA_PATH.format(chunk_index=0, file_index=0)
    data_path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(pa.table(cols), data_path, compression="zstd")
    ep_cols = {k: pa.array(list(v)) for k, v in episodes.items()}
    ep_cols["length"] = pa.array(lengths)
    ep_cols["dataset_from_index"] = pa.array(ends - lengths)
    ep_cols["dataset_to_index"] = pa.array(ends)
    ep_path = root / EPISODES_PATH.format(chunk_index=0, file_index=0)
    ep_path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(pa.table(ep_cols), ep_path, compression="zstd")
    info = {
        "codebase_version": CODEBASE_VERSION,
        "fps": fps,
        "total_episodes": len(lengths),
        "total_frames": n,
        "data_path": DATA_PATH,
        "episodes_path": EPISODES_PATH,
        "features": {k: f.to_json() for k, f in features.items()},
        **dict(extra_info or {}),
    }
    (root / "meta" / "info.json").write_text(json.dumps(info, indent=2, sort_keys=True))
    return info


def _read(path: Path) -> pa.Table:
    return pq.read_table(path, memory_map=True)


def _to_numpy(col: pa.ChunkedArray, feat: Feature) -> np.ndarray:
    arr = col.combine_chunks() if col.num_chunks != 1 else col.chunk(0)
    for _ in feat.shape:
        arr = arr.flatten()  # a slice of the child buffer: no copy
    out = arr.to_numpy(zero_copy_only=True)
    return out.reshape((-1, *feat.shape)) if feat.shape else out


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
            path = r / "meta" / "info.json"
            if not path.is_file():
                raise DatasetError(f"{path}: missing dataset info")
            info = json.loads(path.read_text())
            if info.get("codebase_version") != CODEBASE_VERSION:
                raise DatasetError(
                    f"{path}: codebase version {info.get('codebase_version')!r} is not "
                    f"{CODEBASE_VERSION!r}"
                )
            infos.append(info)
        self.info = infos[0]
        self.features = {
            k: Feature(v["dtype"], tuple(v["shape"]), tuple(v["names"]) if "names" in v else None)
            for k, v in self.info["features"].items()
        }
        for r, info in zip(self.roots, infos, strict=True):
            if info["features"] != self.info["features"]:
                raise DatasetError(f"{r}: features differ from {self.roots[0]}")
        self._tables = [
            _read(r / DATA_PATH.format(chunk_index=0, file_index=0)) for r in self.roots
        ]
        self._episodes = [
            _read(r / EPISODES_PATH.format(chunk_index=0, file_index=0)) for r in self.roots
        ]
        self.fps = float(self.info["fps"])

    @property
    def num_episodes(self) -> int:
        return sum(t.num_rows for t in self._episodes)

    @property
    def num_frames(self) -> int:
        return sum(t.num_rows for t in self._tables)

    def episodes(self) -> dict[str, np.ndarray]:
        """Episode metadata columns over all roots (numpy arrays; strings as object arrays)."""
        table = pa.concat_tables(self._episodes, promote_options="default")
        return {name: table.column(name).to_numpy() for name in table.column_names}

    @property
    def episode_ends(self) -> np.ndarray:
        """Exclusive end frame of each episode in the flat frame arrays."""
        return np.cumsum(self.episodes()["length"])

    def frames(self, name: str) -> np.ndarray:
        """All frames of a feature (or of episode_index/frame_index/timestamp): (N, *shape).

        Zero-copy when the dataset has a single root; concatenated otherwise.
        """
        feat = self.features.get(name, Feature("float64", ()))
        if name not in self.features and name not in ("episode_index", "frame_index", "timestamp"):
            raise DatasetError(f"unknown feature '{name}'; features: {', '.join(self.features)}")
        parts = [_to_numpy(t.column(name), feat) for t in self._tables]
        return parts[0] if len(parts) == 1 else np.concatenate(parts)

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
