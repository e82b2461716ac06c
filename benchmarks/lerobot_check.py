"""LeRobot itself opens a synthesize shard: every feature of every frame against pyarrow.

Opens the shard with ``lerobot.datasets.lerobot_dataset.LeRobotDataset`` (lerobot 0.4.4, local
root, hub offline), reads every frame through ``__getitem__`` and compares each feature (and
LeRobot's own columns) with the same data file read by pyarrow; checks the task of every frame
against its episode row, one ``delta_timestamps`` query (LeRobot's episode bounds and padding),
and ``meta/stats.json`` against LeRobot's own ``compute_episode_stats`` of the same frames
(min/max/mean/std to 1e-5 of the feature's range, count exactly; quantiles, which LeRobot
approximates with histograms, must both lie between the order statistics around q * N).
Prints a table; exits 1 on any mismatch.

lerobot needs torch < 2.11, so this runs in its own virtualenv, never the project's::

    python3.11 -m venv /work/venv-lerobot
    /work/venv-lerobot/bin/pip install lerobot==0.4.4      # pulls torch 2.10
    /work/venv-lerobot/bin/python benchmarks/lerobot_check.py data/synthesize/shard-00000

It imports nothing from dexforge (only lerobot, pyarrow, numpy).
"""

from __future__ import annotations

import os
import sys
import tempfile

os.environ.setdefault("HF_HUB_OFFLINE", "1")  # a local root only: never the hub
os.environ.setdefault("HF_DATASETS_OFFLINE", "1")
os.environ.setdefault("HF_HOME", tempfile.mkdtemp(prefix="lerobot_check_hf_"))

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import pyarrow as pa  # noqa: E402
import pyarrow.parquet as pq  # noqa: E402

QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)


def _arrow_numpy(col: pa.ChunkedArray, shape: tuple[int, ...]) -> np.ndarray:
    arr = col.combine_chunks()
    while pa.types.is_fixed_size_list(arr.type) or pa.types.is_list(arr.type):
        arr = arr.flatten()
    out = arr.to_numpy(zero_copy_only=False)
    return out if shape == (1,) else out.reshape((-1, *shape))


def _stats_rows(root: Path, features: dict, columns: dict[str, np.ndarray]):
    """stats.json vs LeRobot's compute_episode_stats of all frames at once.

    (Not its aggregate_stats of per-episode stats: for a one-frame episode of a multi-axis
    feature LeRobot 0.4.4 returns stats of another shape, and aggregating them fails.)
    """
    from lerobot.datasets.compute_stats import compute_episode_stats

    # float64 copies: on float32 input LeRobot accumulates E[x^2] - E[x]^2 in float32, whose
    # cancellation error (~1e-4 of the range for near-constant channels such as a quaternion's w)
    # would hide the comparison
    theirs = compute_episode_stats({k: v.astype(np.float64) for k, v in columns.items()}, features)
    ours = json.loads((root / "meta/stats.json").read_text())
    rows = {}
    for k, values in columns.items():
        mine = {s: np.asarray(v, dtype=np.float64) for s, v in ours[k].items()}
        ref = {
            s: np.asarray(v, dtype=np.float64).reshape(mine[s].shape) for s, v in theirs[k].items()
        }
        scale = float(np.max(mine["max"] - mine["min"])) or 1.0
        exact = max(float(np.max(np.abs(mine[s] - ref[s]))) for s in ("min", "max", "mean", "std"))
        exact /= scale
        count_ok = mine["count"].tolist() == ref["count"].tolist() == [len(values)]
        # quantile definitions differ (linear vs histogram): both must lie between the order
        # statistics around q*n, widened by LeRobot's histogram bin
        channels = np.sort(values.reshape(len(values), -1).reshape(-1, mine["min"].size), axis=0)
        n = len(channels)
        bin_width = (mine["max"] - mine["min"]) / 5000
        quant, quant_ok = 0.0, True
        for q, key in zip(QUANTILES, ("q01", "q10", "q50", "q90", "q99"), strict=True):
            lo = channels[max(int(np.floor(q * n)) - 1, 0)] - 2 * bin_width
            hi = channels[min(int(np.ceil(q * n)) + 1, n - 1)] + 2 * bin_width
            for v in (mine[key], ref[key]):
                quant_ok &= bool(np.all((lo <= v + 1e-9) & (v - 1e-9 <= hi)))
            quant = max(quant, float(np.max(np.abs(mine[key] - ref[key]))) / scale)
        rows[k] = (exact, quant, count_ok and exact < 1e-5 and quant_ok)
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("shard", type=Path, help="a dataset root, e.g. data/synthesize/shard-00000")
    ap.add_argument("--repo-id", default="dexforge/synthesize", help="name only; nothing fetched")
    args = ap.parse_args()
    root = args.shard.resolve()

    import lerobot
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    t0 = time.process_time()
    ds = LeRobotDataset(args.repo_id, root=root)
    t_open = time.process_time() - t0
    meta = ds.meta
    features = {k: dict(v, shape=tuple(v["shape"])) for k, v in meta.features.items()}
    data = pq.read_table(root / meta.data_path.format(chunk_index=0, file_index=0))
    eps = pq.read_table(next((root / "meta/episodes").glob("chunk-*/file-*.parquet")))
    columns = {k: _arrow_numpy(data.column(k), f["shape"]) for k, f in features.items()}
    n = data.num_rows
    failures = []
    if (len(ds), ds.num_episodes) != (n, eps.num_rows):
        failures.append(f"LeRobot sees {len(ds)} frames / {ds.num_episodes} episodes")

    t0 = time.process_time()
    got = {k: [] for k in features}
    tasks = []
    for i in range(len(ds)):
        item = ds[i]
        for k in features:
            got[k].append(item[k].numpy())
        tasks.append(item["task"])
    t_read = time.process_time() - t0
    ep_tasks = eps.column("tasks").to_pylist()
    ep_of = columns["episode_index"]
    if any(t != ep_tasks[e][0] for t, e in zip(tasks, ep_of, strict=True)):
        failures.append("a frame's task is not its episode's task")

    stat_rows = _stats_rows(root, features, columns)
    print(f"lerobot {lerobot.__version__ if hasattr(lerobot, '__version__') else '?'}: {root}")
    print(f"{len(ds)} frames, {ds.num_episodes} episodes, {meta.total_tasks} tasks, fps {ds.fps},")
    print(f"robot_type {meta.robot_type!r}; open {t_open:.2f} CPU-s, read {t_read:.2f} CPU-s")
    print()
    head = (
        f"{'feature':32s} {'dtype':8s} {'shape':12s} {'frames':>6s} {'torch':>8s} "
        f"{'max|lerobot-arrow|':>18s} {'stats |d|/rng':>13s} {'q |d|/rng':>9s}  ok"
    )
    print(head)
    print("-" * len(head))
    for k, f in features.items():
        mine = np.stack(got[k]).reshape(columns[k].shape)
        diff = float(np.max(np.abs(mine.astype(np.float64) - columns[k].astype(np.float64))))
        exact, quant, stats_ok = stat_rows[k]
        ok = diff == 0.0 and len(got[k]) == n and stats_ok
        if not ok:
            failures.append(k)
        shape = "x".join(map(str, f["shape"]))
        print(
            f"{k:32s} {f['dtype']:8s} {shape:12s} {len(got[k]):6d} "
            f"{str(got[k][0].dtype):>8s} {diff:18.3g} {exact:13.2g} {quant:9.2g}  "
            f"{'yes' if ok else 'NO'}"
        )

    # delta_timestamps: LeRobot clamps to the episode and pads across its bounds
    last = int(eps.column("dataset_to_index").to_numpy()[0]) - 1
    windowed = LeRobotDataset(
        args.repo_id, root=root, delta_timestamps={"action": [0.0, 1.0 / ds.fps]}
    )
    item = windowed[last]
    want = np.stack([columns["action"][last], columns["action"][last]])
    if not (
        np.array_equal(item["action"].numpy(), want)
        and item["action_is_pad"].tolist() == [False, True]
    ):
        failures.append("delta_timestamps window at an episode end")
    print()
    print(f"delta_timestamps window at the end of episode 0: pad {item['action_is_pad'].tolist()}")
    if failures:
        print(f"FAILED: {', '.join(failures)}")
        return 1
    print("every feature of every frame matches")
    return 0


if __name__ == "__main__":
    sys.exit(main())
