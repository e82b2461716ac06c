"""LeRobot v3.0's layout contract, checked without lerobot installed.

``layout_problems`` restates what ``LeRobotDataset`` (lerobot 0.4.4) reads from a v3.0 root, from
its source rather than from the writer's constants, so a writer bug shows up as a problem.
``benchmarks/lerobot_check.py`` opens a real shard with lerobot itself.
"""

import json
import re

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

INFO_KEYS = {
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
}
LEROBOT_COLUMNS = {"timestamp", "frame_index", "episode_index", "index", "task_index"}
EPISODE_COLUMNS = {
    "episode_index",
    "tasks",
    "length",
    "data/chunk_index",
    "data/file_index",
    "dataset_from_index",
    "dataset_to_index",
    "meta/episodes/chunk_index",
    "meta/episodes/file_index",
}
STATS = {"min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99"}


def _arrow_matches(t: pa.DataType, dtype: str, shape: list[int]) -> bool:
    if shape == [1]:
        return t == pa.from_numpy_dtype(np.dtype(dtype))
    for n in shape:
        if not (pa.types.is_fixed_size_list(t) and t.list_size == n):
            return False
        t = t.value_type
    return t == pa.from_numpy_dtype(np.dtype(dtype))


def layout_problems(root) -> list[str]:
    """Every way ``root`` departs from the LeRobot v3.0 layout (empty when it conforms)."""
    bad = []
    info = json.loads((root / "meta/info.json").read_text())
    if missing := INFO_KEYS - set(info):
        bad.append(f"info.json lacks {sorted(missing)}")
    if info.get("codebase_version") != "v3.0":
        bad.append(f"codebase_version {info.get('codebase_version')!r}")
    if not isinstance(info.get("fps"), int) or not isinstance(info.get("chunks_size"), int):
        bad.append("fps and chunks_size must be ints")
    if info.get("data_path") != "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet":
        bad.append(f"data_path {info.get('data_path')!r}")
    feats = info["features"]
    if missing := LEROBOT_COLUMNS - set(feats):
        bad.append(f"features lack {sorted(missing)}")
    for k, f in feats.items():
        if set(f) < {"dtype", "shape", "names"} or not f["shape"] or "/" in k:
            bad.append(f"feature {k}: {f}")
        elif f["names"] is not None and len(f["shape"]) == 1 and len(f["names"]) != f["shape"][0]:
            bad.append(f"feature {k}: {len(f['names'])} names for shape {f['shape']}")
    data = pq.read_table(root / info["data_path"].format(chunk_index=0, file_index=0))
    if set(data.column_names) != set(feats):
        bad.append(f"data columns {sorted(set(data.column_names) ^ set(feats))} vs features")
        return bad
    for k, f in feats.items():
        if not _arrow_matches(data.schema.field(k).type, f["dtype"], f["shape"]):
            bad.append(f"column {k}: {data.schema.field(k).type} is not {f['dtype']}{f['shape']}")
    eps = pq.read_table(next((root / "meta/episodes").glob("chunk-*/file-*.parquet")))
    if missing := EPISODE_COLUMNS - set(eps.column_names):
        bad.append(f"episodes lack {sorted(missing)}")
        return bad
    col = {k: data.column(k).to_numpy() for k in LEROBOT_COLUMNS}
    n, e = data.num_rows, eps.num_rows
    lengths = eps.column("length").to_numpy()
    start, end = (
        eps.column("dataset_from_index").to_numpy(),
        eps.column("dataset_to_index").to_numpy(),
    )
    if (info["total_frames"], info["total_episodes"], info["splits"]) != (
        n,
        e,
        {"train": f"0:{e}"},
    ):
        bad.append("totals or splits do not match the files")
    if not np.array_equal(col["index"], np.arange(n)):
        bad.append("index is not 0..N-1")
    if not np.array_equal(eps.column("episode_index").to_numpy(), np.arange(e)):
        bad.append("episodes' episode_index is not 0..E-1")
    if not (np.array_equal(start, np.r_[0, end[:-1]]) and np.array_equal(end - start, lengths)):
        bad.append("dataset_from/to_index are not contiguous with the lengths")
    if not np.array_equal(col["episode_index"], np.repeat(np.arange(e), lengths)):
        bad.append("frames' episode_index does not follow the episode rows")
    if not np.array_equal(col["frame_index"], np.arange(n) - np.repeat(start, lengths)):
        bad.append("frame_index does not restart at 0 in every episode")
    if not np.allclose(col["timestamp"], col["frame_index"] / info["fps"], atol=1e-6):
        bad.append("timestamp != frame_index / fps")
    tasks = pq.read_table(root / "meta/tasks.parquet")
    pandas_meta = json.loads(tasks.schema.metadata[b"pandas"])
    (index_col,) = pandas_meta["index_columns"]
    names = tasks.column(index_col).to_pylist()
    if not np.array_equal(tasks.column("task_index").to_numpy(), np.arange(len(names))):
        bad.append("task_index of tasks.parquet is not 0..T-1")
    if len(set(names)) != len(names) or info["total_tasks"] != len(names):
        bad.append("tasks are not unique or total_tasks is wrong")
    ep_tasks = eps.column("tasks").to_pylist()
    frame_task = [names[i] if 0 <= i < len(names) else None for i in col["task_index"]]
    if any(t not in ep_tasks[i] for t, i in zip(frame_task, col["episode_index"], strict=True)):
        bad.append("a frame's task_index names a task its episode row does not list")
    stats = json.loads((root / "meta/stats.json").read_text())
    for k, f in feats.items():
        s = {key: np.asarray(v) for key, v in stats.get(k, {}).items()}
        if set(s) != STATS:
            bad.append(f"stats of {k}: {sorted(s)}")
            continue
        want = (f["shape"][-1],)
        if s["count"].tolist() != [n] or any(s[q].shape != want for q in STATS - {"count"}):
            bad.append(f"stats of {k}: count {s['count']} or shapes not {want}")
            continue
        flat = data.column(k).combine_chunks()
        while pa.types.is_fixed_size_list(flat.type):
            flat = flat.flatten()
        per_channel = flat.to_numpy().reshape(-1, want[0]).astype(np.float64)
        if not np.allclose(s["mean"], per_channel.mean(0)) or not np.allclose(
            s["max"], per_channel.max(0)
        ):
            bad.append(f"stats of {k} do not match its data")
    for k in eps.column_names:
        if k.startswith("stats/") and not re.fullmatch(r"stats/[^/]+/\w+", k):
            bad.append(f"episode column {k}")
    return bad
