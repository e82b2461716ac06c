"""Episode datasets in the LeRobot v3.0 layout (``LeRobotDataset`` of lerobot 0.4.4 opens them).

Layout under a root directory (one dataset per shard)::

    meta/info.json                           codebase_version "v3.0", robot_type, fps, totals,
                                             chunk/file sizes, path templates, features
    meta/stats.json                          per-feature min/max/mean/std/count/q01..q99
    meta/tasks.parquet                       task strings (pandas index) -> task_index
    meta/episodes/chunk-000/file-000.parquet one row per episode: episode_index, tasks, length,
                                             data/meta file indices, dataset_from/to_index,
                                             stats/<feature>/<stat>, and the caller's metadata
    data/chunk-000/file-000.parquet          one row per frame: every feature (vectors as
                                             fixed-size lists), timestamp, frame_index,
                                             episode_index, index, task_index

``episode_index`` is the episode's position (0..N-1) and ``index`` the frame's position in the
dataset, as LeRobot requires; stable ids that must be unique across shards go in the caller's
metadata (synthesize's ``episode_id``). Frames of one episode are contiguous. dexforge-specific
data (tactile arrays, contact labels, object ids, provenance) are ordinary features or episode
columns, which LeRobot carries through.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from stages.datasets.stats import feature_stats, stats_to_json

__all__ = [
    "CODEBASE_VERSION",
    "DEFAULT_FEATURES",
    "DatasetError",
    "Feature",
    "write_episodes",
]

CODEBASE_VERSION = "v3.0"
CHUNKS_SIZE = 1000  # LeRobot's default: files per chunk directory
DATA_FILES_SIZE_IN_MB = 100  # LeRobot's default file size before a writer starts a new file
VIDEO_FILES_SIZE_IN_MB = 200
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
INFO_PATH = "meta/info.json"
STATS_PATH = "meta/stats.json"
TASKS_PATH = "meta/tasks.parquet"
RESERVED_EPISODE_COLUMNS = (
    "episode_index",
    "tasks",
    "length",
    "data/chunk_index",
    "data/file_index",
    "dataset_from_index",
    "dataset_to_index",
    "meta/episodes/chunk_index",
    "meta/episodes/file_index",
)


INFO_KEYS = (
    "codebase_version",
    "robot_type",
    "total_episodes",
    "total_frames",
    "total_tasks",
    "chunks_size",
    "data_files_size_in_mb",
    "video_files_size_in_mb",
    "fps",
    "splits",
    "data_path",
    "video_path",
    "features",
)


class DatasetError(ValueError):
    """A dataset that is malformed or does not match its info.json."""


@dataclass(frozen=True)
class Feature:
    """One per-frame feature: numpy dtype name, per-frame shape, optional axis names.

    Shape ``()`` is a per-frame scalar; info.json spells it ``[1]`` and the data file stores it as
    a plain column, as LeRobot does.
    """

    dtype: str
    shape: tuple[int, ...]
    names: tuple[str, ...] | None = None

    @property
    def scalar(self) -> bool:
        return self.shape in ((), (1,))

    def to_json(self) -> dict[str, Any]:
        shape = [1] if self.scalar else list(self.shape)
        return {
            "dtype": self.dtype,
            "shape": shape,
            "names": list(self.names) if self.names is not None else None,
        }

    @staticmethod
    def from_json(spec: Mapping[str, Any]) -> Feature:
        names = spec.get("names")
        return Feature(spec["dtype"], tuple(spec["shape"]), tuple(names) if names else None)


DEFAULT_FEATURES = {  # what LeRobot adds to every dataset, in its order
    "timestamp": Feature("float32", (1,)),
    "frame_index": Feature("int64", (1,)),
    "episode_index": Feature("int64", (1,)),
    "index": Feature("int64", (1,)),
    "task_index": Feature("int64", (1,)),
}


def _column(values: np.ndarray, feature: Feature, name: str) -> pa.Array:
    arr = np.ascontiguousarray(values, dtype=np.dtype(feature.dtype))
    if feature.scalar:
        if arr.shape[1:] not in ((), (1,)):
            raise DatasetError(f"feature '{name}': per-frame shape {arr.shape[1:]} is not scalar")
        return pa.array(arr.reshape(-1))
    if arr.shape[1:] != feature.shape:
        raise DatasetError(f"feature '{name}': per-frame shape {arr.shape[1:]} != {feature.shape}")
    flat = pa.array(arr.reshape(-1))
    for n in reversed(feature.shape):
        flat = pa.FixedSizeListArray.from_arrays(flat, n)
    return flat


def _integer_fps(fps: float) -> int:
    if not (math.isfinite(fps) and fps > 0 and float(fps).is_integer()):
        raise DatasetError(f"fps must be a positive whole number (LeRobot stores an int): {fps}")
    return int(fps)


def _task_table(tasks: Sequence[str]) -> tuple[list[str], np.ndarray]:
    """Distinct tasks in order of first use, and each episode's task_index."""
    order: dict[str, int] = {}
    for t in tasks:
        if not isinstance(t, str) or not t:
            raise DatasetError(f"every episode needs a non-empty task string, got {t!r}")
        order.setdefault(t, len(order))
    return list(order), np.array([order[t] for t in tasks], dtype=np.int64)


def _write_tasks(path: Path, tasks: list[str]) -> None:
    """meta/tasks.parquet as ``pandas.DataFrame({"task_index": ...}, index=tasks).to_parquet``
    writes it: the task strings are the (unnamed) pandas index, so ``tasks.iloc[i].name`` is the
    task of task_index ``i``."""
    index_col = "__index_level_0__"
    pandas_meta = {
        "index_columns": [index_col],
        "column_indexes": [
            {
                "name": None,
                "field_name": None,
                "pandas_type": "unicode",
                "numpy_type": "object",
                "metadata": {"encoding": "UTF-8"},
            }
        ],
        "columns": [
            {
                "name": "task_index",
                "field_name": "task_index",
                "pandas_type": "int64",
                "numpy_type": "int64",
                "metadata": None,
            },
            {
                "name": None,
                "field_name": index_col,
                "pandas_type": "unicode",
                "numpy_type": "object",
                "metadata": None,
            },
        ],
        "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": "2.2.3",
    }
    table = pa.table(
        {
            "task_index": pa.array(np.arange(len(tasks), dtype=np.int64)),
            index_col: pa.array(tasks, pa.string()),
        }
    ).replace_schema_metadata({"pandas": json.dumps(pandas_meta)})
    pq.write_table(table, path)


def _episode_stats(
    columns: Mapping[str, np.ndarray], lengths: np.ndarray
) -> tuple[dict[str, dict[str, np.ndarray]], dict[str, list]]:
    """Dataset statistics and the per-episode ``stats/<feature>/<stat>`` columns."""
    dataset = {name: feature_stats(v) for name, v in columns.items()} if lengths.sum() else {}
    per_episode: dict[str, list] = {}
    starts = np.cumsum(lengths) - lengths
    for name, values in columns.items():
        for s, n in zip(starts, lengths, strict=True):
            for key, v in feature_stats(values[s : s + n]).items():
                per_episode.setdefault(f"stats/{name}/{key}", []).append(v.tolist())
    return dataset, per_episode


def write_episodes(
    root: Path,
    features: Mapping[str, Feature],
    frames: Mapping[str, np.ndarray],
    episode_lengths: Sequence[int],
    episodes: Mapping[str, Sequence[Any]],
    *,
    fps: float,
    tasks: Sequence[str],
    robot_type: str | None = None,
    extra_info: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Writes one LeRobot v3.0 dataset (a single chunk/file pair, as one shard holds).

    Args:
        root: output directory (created).
        features: per-frame feature specs (not the LeRobot defaults, which are added).
        frames: name -> (n_frames, *shape) array for every feature.
        episode_lengths: frames per episode (each >= 1), in storage order.
        episodes: per-episode metadata columns (each of length n_episodes), stored beside
            LeRobot's own episode columns; none may use a reserved name (``episode_index`` is
            the position, assigned here).
        fps: frames per second of the stored data (a whole number, as LeRobot stores an int).
        tasks: the task string of each episode (LeRobot's language instruction).
        robot_type: info.json's robot_type.
        extra_info: more keys for info.json.

    Returns:
        The info.json content.
    """
    lengths = np.asarray(episode_lengths, dtype=np.int64)
    n, n_eps = int(lengths.sum()), len(lengths)
    fps_int = _integer_fps(fps)
    _check_inputs(features, frames, lengths, episodes, tasks)
    task_names, episode_task = _task_table(tasks)
    if clash := sorted(set(extra_info or {}) & set(INFO_KEYS)):
        raise DatasetError(f"extra_info keys {clash} are info.json keys that LeRobot defines")
    cols, stats, ep_stats = _frame_columns(features, frames, lengths, fps_int, episode_task)

    root = Path(root)
    data_path = root / DATA_PATH.format(chunk_index=0, file_index=0)
    data_path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(pa.table(cols), data_path, compression="zstd")
    ep_path = root / EPISODES_PATH.format(chunk_index=0, file_index=0)
    ep_path.parent.mkdir(parents=True, exist_ok=True)
    ep_table = pa.table(_episode_columns(lengths, tasks, episodes, ep_stats))
    pq.write_table(ep_table, ep_path, compression="zstd")
    _write_tasks(root / TASKS_PATH, task_names)
    (root / STATS_PATH).write_text(json.dumps(stats_to_json(stats), indent=2))
    data_mb = math.ceil(data_path.stat().st_size / 2**20)
    info = {
        "codebase_version": CODEBASE_VERSION,
        "robot_type": robot_type,
        "total_episodes": n_eps,
        "total_frames": n,
        "total_tasks": len(task_names),
        "chunks_size": CHUNKS_SIZE,
        "data_files_size_in_mb": max(DATA_FILES_SIZE_IN_MB, data_mb),
        "video_files_size_in_mb": VIDEO_FILES_SIZE_IN_MB,
        "fps": fps_int,
        "splits": {"train": f"0:{n_eps}"},
        "data_path": DATA_PATH,
        "video_path": None,
        "features": {k: f.to_json() for k, f in {**features, **DEFAULT_FEATURES}.items()},
    }
    info.update(extra_info or {})
    (root / INFO_PATH).write_text(json.dumps(info, indent=2))
    return info


def _frame_columns(
    features: Mapping[str, Feature],
    frames: Mapping[str, np.ndarray],
    lengths: np.ndarray,
    fps: int,
    episode_task: np.ndarray,
) -> tuple[dict[str, pa.Array], dict[str, dict[str, np.ndarray]], dict[str, list]]:
    """The data parquet's columns (the features, then LeRobot's defaults), the dataset
    statistics and the per-episode stats columns."""
    n, n_eps = int(lengths.sum()), len(lengths)
    frame_index = np.concatenate([np.arange(k) for k in lengths]) if n else np.zeros(0, np.int64)
    defaults = {
        "timestamp": (frame_index / fps).astype(np.float32),
        "frame_index": frame_index.astype(np.int64),
        "episode_index": np.repeat(np.arange(n_eps, dtype=np.int64), lengths),
        "index": np.arange(n, dtype=np.int64),
        "task_index": np.repeat(episode_task, lengths),
    }
    cols = {}
    for name, feat in features.items():
        if len(frames[name]) != n:
            raise DatasetError(f"feature '{name}' has {len(frames[name])} frames, expected {n}")
        cols[name] = _column(frames[name], feat, name)
    cols.update({name: pa.array(v) for name, v in defaults.items()})
    numeric = {name: np.asarray(frames[name]) for name in features} | defaults
    stats, ep_stats = _episode_stats(numeric, lengths)
    return cols, stats, ep_stats


def _check_inputs(
    features: Mapping[str, Feature],
    frames: Mapping[str, np.ndarray],
    lengths: np.ndarray,
    episodes: Mapping[str, Sequence[Any]],
    tasks: Sequence[str],
) -> None:
    """Raises DatasetError on the first inconsistency of write_episodes' arguments."""
    n_eps = len(lengths)
    if (lengths < 1).any():
        empty = np.flatnonzero(lengths < 1).tolist()
        raise DatasetError(
            f"episodes {empty} have no frames; every episode needs at least one frame"
        )
    if set(frames) != set(features):
        raise DatasetError(f"frames {sorted(frames)} do not match features {sorted(features)}")
    clash = sorted(set(features) & set(DEFAULT_FEATURES))
    clash += sorted(set(episodes) & set(RESERVED_EPISODE_COLUMNS))
    clash += [k for k in [*features, *episodes] if "/" in k]
    if clash:
        raise DatasetError(
            f"names {clash} are reserved by LeRobot v3.0 (or contain '/'); reserved: "
            f"{', '.join([*DEFAULT_FEATURES, *RESERVED_EPISODE_COLUMNS])}"
        )
    for k, v in episodes.items():
        if len(v) != n_eps:
            raise DatasetError(f"episode column '{k}' has {len(v)} rows, expected {n_eps}")
    if len(tasks) != n_eps:
        raise DatasetError(f"{len(tasks)} tasks given for {n_eps} episodes (one task per episode)")


def _episode_columns(
    lengths: np.ndarray,
    tasks: Sequence[str],
    episodes: Mapping[str, Sequence[Any]],
    ep_stats: Mapping[str, list],
) -> dict[str, pa.Array]:
    """The episodes parquet's columns: LeRobot's own, then the metadata and stats columns."""
    n_eps = len(lengths)
    ends = np.cumsum(lengths)
    zeros = np.zeros(n_eps, dtype=np.int64)
    return {
        "episode_index": pa.array(np.arange(n_eps, dtype=np.int64)),
        "tasks": pa.array([[t] for t in tasks], pa.list_(pa.string())),
        "length": pa.array(lengths),
        "data/chunk_index": pa.array(zeros),
        "data/file_index": pa.array(zeros),
        "dataset_from_index": pa.array(ends - lengths),
        "dataset_to_index": pa.array(ends),
        "meta/episodes/chunk_index": pa.array(zeros),
        "meta/episodes/file_index": pa.array(zeros),
        **{k: pa.array(list(v)) for k, v in episodes.items()},
        **{k: pa.array(v) for k, v in ep_stats.items()},
    }
