"""What a PPO run writes besides the policy: learning curves, TensorBoard events, checkpoints.

- :class:`CurveWriter` is the run's rsl-rl log writer (``cfg["logger"] = {"class_name":
  WRITER_CLASS}``, rsl-rl's ``LogWriter`` extension point). rsl-rl's logger hands it every
  scalar it logs per iteration (``Train/mean_reward``, ``Loss/*``, ``Policy/mean_std``, the
  environment's ``extras["log"]`` means); it keeps them as rows. The wall-clock ones
  (``Perf/*``, ``*/time``) are left out, so the curves are a pure function of the run.
- :func:`write_curves` writes the rows as ``curves.csv`` (``dvc plots``: x ``env_steps``, y
  ``mean_return``) and as a TensorBoard event file ``tb/events.out.tfevents.dexforge``
  (TensorBoard's own record writer and protos; ``wall_time`` is the iteration, not a clock, so
  the file's bytes are reproducible).
- :func:`save_checkpoint` / :func:`load_checkpoint`: rsl-rl's ``PPO.save()`` dict (actor,
  critic, optimizer: the adaptive learning rate lives in its param groups) plus what rsl-rl
  does not keep and a bit-identical resume needs: torch's RNG state, the environment's state,
  the logger's episode buffers and the curve rows. Written through a temporary file and a
  rename, so a kill never leaves half a checkpoint.
"""

from __future__ import annotations

import collections
import csv
import math
import os
from pathlib import Path
from typing import Any

import torch
from rsl_rl.utils.log_writer import LogWriter
from tensorboard.compat.proto.event_pb2 import Event
from tensorboard.compat.proto.summary_pb2 import Summary
from tensorboard.summary.writer.record_writer import RecordWriter

__all__ = [
    "CURVES_FILE",
    "CheckpointError",
    "CurveWriter",
    "TB_FILE",
    "WRITER_CLASS",
    "load_checkpoint",
    "read_curves",
    "save_checkpoint",
    "write_curves",
]

WRITER_CLASS = "stages.compose.ppo_log:CurveWriter"
CURVES_FILE = "curves.csv"
TB_FILE = "tb/events.out.tfevents.dexforge"
CHECKPOINT_FORMAT = 1

#: rsl-rl's tag -> the curve column it becomes
COLUMNS = {
    "Train/mean_reward": "mean_return",
    "Train/mean_episode_length": "mean_episode_length",
    "/episode/success": "success",
    "Loss/value": "value_loss",
    "Loss/surrogate": "surrogate_loss",
    "Loss/entropy": "entropy",
    "Loss/learning_rate": "learning_rate",
    "Policy/mean_std": "action_std",
}


class CheckpointError(ValueError):
    """A resume checkpoint that cannot be read."""


def _column(tag: str) -> str:
    return COLUMNS.get(tag, tag.lstrip("/"))


class CurveWriter(LogWriter):
    """rsl-rl log writer keeping the deterministic scalars of every iteration."""

    def __init__(self, log_dir: str | None = None, **_: Any):
        self.log_dir = log_dir
        self.rows: dict[int, dict[str, float]] = {}

    def add_scalar(self, tag: str, scalar_value: float, global_step: int) -> None:
        if tag.startswith("Perf/") or tag.endswith("/time"):
            return  # wall clock: the stage's timings, not the curves
        value = float(scalar_value.item() if torch.is_tensor(scalar_value) else scalar_value)
        if not math.isfinite(value):
            return  # rsl-rl's mean of no values (no episode ended this iteration): no point
        self.rows.setdefault(int(global_step), {})[_column(tag)] = value

    def take_rows(self, steps_per_iteration: int) -> list[dict[str, float]]:
        """The rows logged so far (iteration order), then forgets them."""
        out = []
        for it in sorted(self.rows):
            row = {"iteration": it, "env_steps": (it + 1) * steps_per_iteration}
            out.append({**row, **self.rows[it]})
        self.rows = {}
        return out


def _columns(rows: list[dict[str, float]]) -> list[str]:
    cols = list(dict.fromkeys(k for r in rows for k in r))
    known = ["iteration", "env_steps", *COLUMNS.values()]
    return [c for c in known if c in cols] + sorted(c for c in cols if c not in known)


def _fmt(v: float | None) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return ""
    return str(int(v)) if float(v).is_integer() and abs(v) < 2**53 else f"{v:.7g}"


def write_curves(rows: list[dict[str, float]], out_dir: Path) -> None:
    """``curves.csv`` and the TensorBoard event file of a run's rows."""
    out_dir = Path(out_dir)
    cols = _columns(rows)
    with open(out_dir / CURVES_FILE, "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(cols)
        for r in rows:
            w.writerow([_fmt(r.get(c)) for c in cols])
    tb = out_dir / TB_FILE
    tb.parent.mkdir(parents=True, exist_ok=True)
    with open(tb, "wb") as f:
        rec = RecordWriter(f)
        rec.write(Event(wall_time=0.0, file_version="brain.Event:2").SerializeToString())
        for r in rows:
            it = int(r["iteration"])
            values = [
                Summary.Value(tag=c, simple_value=float(r[c]))
                for c in cols
                if c not in ("iteration",) and c in r
            ]
            event = Event(wall_time=float(it), step=it, summary=Summary(value=values))
            rec.write(event.SerializeToString())
        rec.flush()


def read_curves(path: Path) -> list[dict[str, float | None]]:
    """The rows of a ``curves.csv`` (empty cells: None)."""
    with open(path, newline="") as f:
        return [
            {k: (float(v) if v != "" else None) for k, v in row.items()}
            for row in csv.DictReader(f)
        ]


def _logger_state(logger: Any) -> dict[str, Any]:
    return {
        "rewbuffer": list(logger.rewbuffer),
        "lenbuffer": list(logger.lenbuffer),
        "cur_reward_sum": logger.cur_reward_sum.clone(),
        "cur_episode_length": logger.cur_episode_length.clone(),
        "tot_timesteps": logger.tot_timesteps,
    }


def save_checkpoint(path: Path, runner: Any, vec: Any, done: int, rows: list[dict]) -> None:
    """Everything a resume at iteration ``done`` needs, atomically."""
    state = runner.alg.save()
    state["iter"] = done
    state["infos"] = {
        "format": CHECKPOINT_FORMAT,
        "torch_rng": torch.get_rng_state(),
        "env": vec.get_state(),
        "logger": _logger_state(runner.logger),
        "rows": rows,
    }
    tmp = Path(path).with_suffix(".tmp")
    torch.save(state, tmp)
    os.replace(tmp, path)


def load_checkpoint(path: Path, runner: Any, vec: Any) -> tuple[int, list[dict]]:
    """Restores a run from ``path``; returns (iterations done, curve rows so far).

    Raises:
        CheckpointError: unreadable, of another format, or of another network shape.
    """
    try:
        infos = runner.load(str(path), map_location="cpu")
    except Exception as exc:  # torch raises many types for a damaged file
        first = (str(exc).splitlines() or [type(exc).__name__])[0]
        raise CheckpointError(
            f"resume checkpoint {path} cannot be loaded ({first}); delete it to start over"
        ) from None
    if not isinstance(infos, dict) or infos.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(
            f"resume checkpoint {path} is not a dexforge PPO checkpoint of format "
            f"{CHECKPOINT_FORMAT}; delete it to start over"
        )
    torch.set_rng_state(infos["torch_rng"])
    vec.set_state(infos["env"])
    lg = runner.logger
    saved = infos["logger"]
    lg.rewbuffer = collections.deque(saved["rewbuffer"], maxlen=lg.rewbuffer.maxlen)
    lg.lenbuffer = collections.deque(saved["lenbuffer"], maxlen=lg.lenbuffer.maxlen)
    lg.cur_reward_sum = saved["cur_reward_sum"].clone()
    lg.cur_episode_length = saved["cur_episode_length"].clone()
    lg.tot_timesteps = saved["tot_timesteps"]
    done = int(runner.current_learning_iteration)
    return done, list(infos["rows"])
