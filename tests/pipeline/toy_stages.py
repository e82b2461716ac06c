"""Two tiny stages used to test the framework: ``toy_numbers`` -> ``toy_total``."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field

from pipeline.errors import InputError, UsageError
from pipeline.registry import ItemResult, ShardOutput, Stage, register

_ERRORS = {
    "InputError": InputError,
    "ZeroDivisionError": ZeroDivisionError,
    "MemoryError": MemoryError,
    "UsageError": UsageError,
}


@dataclass(frozen=True)
class NumbersConfig:
    n_items: int = field(default=10, metadata={"range": (0, 10_000)})
    num_shards: int = field(default=1, metadata={"range": (1, 1000)})
    seed: int = 0
    sleep: float = field(default=0.0, metadata={"range": (0.0, 60.0)})
    reject_every: int = field(default=0, metadata={"range": (0, 1000)})
    fail_on: int = -1  # this item's process raises (-2: every item's; -3: write_shard)
    fail_with: str = field(
        default="InputError",
        metadata={"choices": ("InputError", "ZeroDivisionError", "MemoryError", "UsageError")},
    )
    cached: bool = False  # keep each item's value in the stage's content cache
    mode: str = field(default="uniform", metadata={"choices": ("uniform", "normal")})
    scale: tuple[float, ...] = (1.0,)
    costs: tuple[float, ...] = ()  # item_cost of item i: costs[i % len(costs)] (else 1)
    gpus: int = field(default=0, metadata={"range": (0, 8)})  # GPUs an item asks a cluster for


@register
class ToyNumbers(Stage):
    name = "toy_numbers"
    summary = "draws one random number per item"
    config = NumbersConfig
    outputs = "values.json"

    def plan(self, cfg, upstream, repo_root):
        return [f"item-{i}" for i in range(cfg.n_items)]

    uses_cache = True
    timing_files = ("report.txt",)

    def resources(self, cfg):
        return {"CPU": 1.0, **({"GPU": float(cfg.gpus)} if cfg.gpus else {})}

    def item_cost(self, item, cfg):
        i = int(item.split("-")[1])
        return float(cfg.costs[i % len(cfg.costs)]) if cfg.costs else 1.0

    def process(self, item, ctx):
        if ctx.cfg.fail_on in (ctx.index, -2):
            raise _ERRORS[ctx.cfg.fail_with](f"{item}: bad input on purpose")
        time.sleep(ctx.cfg.sleep)
        if ctx.cfg.cached:
            value = self._cached_value(item, ctx)
        else:
            value = self._value(ctx)
        (ctx.out_dir / "items").mkdir(exist_ok=True)
        (ctx.out_dir / "items" / f"{item}.txt").write_text(repr(value))
        (ctx.out_dir / "items" / f"{item}.code").write_text(ctx.stage_code)
        if ctx.cfg.reject_every and ctx.index % ctx.cfg.reject_every == 0:
            return ItemResult(item, False, "divisible", {"value": value})
        return ItemResult(item, True, None, {"value": value}, payload=value)

    @staticmethod
    def _value(ctx):
        rng = ctx.rng()
        value = float(rng.uniform() if ctx.cfg.mode == "uniform" else rng.normal())
        return value * ctx.cfg.scale[0]

    def _cached_value(self, item, ctx):
        entry = ctx.out_dir / "cached" / item
        key = f"{item}-{ctx.cfg.seed}-{ctx.cfg.mode}-{ctx.cfg.scale[0]}"
        if ctx.restore(key, entry):
            return float((entry / "value.txt").read_text())
        value = self._value(ctx)
        entry.mkdir(parents=True)
        (entry / "value.txt").write_text(repr(value))
        ctx.remember(key, entry)
        return value

    def write_shard(self, results, ctx):
        t0 = time.perf_counter()
        if ctx.cfg.fail_on == -3:  # a bug in shard-level code
            raise KeyError("no such column")
        values = {r.key: r.payload for r in results if r.accepted}
        (ctx.out_dir / "values.json").write_text(json.dumps(values, sort_keys=True))
        (ctx.out_dir / "order.txt").write_text("".join(f"{r.key}\n" for r in results))
        # a wall-clock report: a declared timing file, outside the artifact id
        (ctx.out_dir / "report.txt").write_text(f"written at {time.time()}\n")
        return ShardOutput(
            {"items": len(results), "accepted": len(values)},
            {"sum": sum(values.values())},
            {"write_s": time.perf_counter() - t0, "at": time.time()},
        )

    def metrics(self, summaries):
        return {"sum": sum(s["sum"] for s in summaries)}

    def gather(self, shard_dirs, cfg, upstream, out_dir, repo_root=None):
        values = {}
        for d in shard_dirs:
            values.update(json.loads((d / "values.json").read_text()))
        (out_dir / "all_values.json").write_text(json.dumps(values, sort_keys=True))
        return {"n": len(values)}


@dataclass(frozen=True)
class TotalConfig:
    offset: float = 0.0


@register
class ToyTotal(Stage):
    name = "toy_total"
    summary = "sums the numbers"
    config = TotalConfig
    inputs = ("toy_numbers",)
    outputs = "total.json"

    def plan(self, cfg, upstream, repo_root):
        return ["total"]

    def process(self, item, ctx):
        total = ctx.cfg.offset
        for path in ctx.upstream["toy_numbers"].glob("values.json"):
            total += sum(json.loads(path.read_text()).values())
        return ItemResult(item, True, None, {"total": total}, payload=total)

    def write_shard(self, results, ctx):
        (ctx.out_dir / "total.json").write_text(json.dumps({"total": results[0].payload}))
        return ShardOutput({"items": 1}, {"total": results[0].payload})
