"""Argument parsing and dispatch behind ``python -m pipeline.stage``."""

from __future__ import annotations

import argparse
import json
import os
import sys
import traceback
from pathlib import Path

from pipeline import artifacts
from pipeline.config import apply_overrides, describe_config, load_params
from pipeline.errors import DexforgeError
from pipeline.executors import EXECUTORS, make_executor
from pipeline.failures import DEBUG_ENV, debug_enabled, failure_lines
from pipeline.ray_executor import RayExecutor  # noqa: F401  (registers --executor ray)
from pipeline.registry import (
    all_stages,
    get_stage,
    load_stage_package,
    stage_module,
    stage_names,
)
from pipeline.runner import RunSpec, ShardReport, gather_stage, load_configs, run_stage

__all__ = ["build_parser", "run", "repo_root", "EXECUTOR_ENV"]

#: The default of ``--executor`` (``DEXFORGE_EXECUTOR=ray RAY_ADDRESS=HOST:PORT dvc repro``).
EXECUTOR_ENV = "DEXFORGE_EXECUTOR"


def repo_root() -> Path:
    """The project root: the directory holding params.yaml (cwd or above), else cwd."""
    here = Path.cwd().resolve()
    for d in (here, *here.parents):
        if (d / "params.yaml").is_file() and (d / "pipeline").is_dir():
            return d
    return here


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m pipeline.stage",
        description="Run one dexforge stage (or list the stage graph, or verify an artifact).",
    )
    p.add_argument("name", nargs="?", help="stage to run (see --list)")
    p.add_argument("--list", action="store_true", help="print the stage graph and exit")
    p.add_argument("--verify", metavar="PATH", help="verify an artifact tree (data/<stage>)")
    p.add_argument("--describe", action="store_true", help="print the stage's parameters")
    p.add_argument("--shard", type=int, help="run only this shard index (0-based)")
    p.add_argument("--num-shards", type=int, help="override the stage's num_shards param")
    p.add_argument("--workers", type=int, default=None, help="worker processes (default: cores)")
    p.add_argument(
        "--executor",
        default=os.environ.get(EXECUTOR_ENV, "local"),
        help=f"one of {', '.join(EXECUTORS)} (ray: every shard's items as tasks on a Ray "
        f"cluster, docs/cluster.md; default: ${EXECUTOR_ENV}, else local)",
    )
    p.add_argument(
        "--address",
        default=None,
        help="the Ray cluster's HOST:PORT for --executor ray (default: $RAY_ADDRESS)",
    )
    p.add_argument("--params", type=Path, default=None, help="params file (default params.yaml)")
    p.add_argument(
        "--profile",
        default="default",
        help="params profile: default, or a name under params.yaml's profiles (study, full)",
    )
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="SECTION.KEY=VALUE",
        help="override one parameter (repeatable)",
    )
    p.add_argument("--data", type=Path, default=None, help="artifact root (default data/)")
    p.add_argument("--force", action="store_true", help="recompute shards that verify")
    p.add_argument(
        "--strict",
        action="store_true",
        help="exit 1 when any item failed (failed items are rejected and the rest is "
        "published either way)",
    )
    p.add_argument(
        "--traceback",
        action="store_true",
        help=f"print full tracebacks of errors (also {DEBUG_ENV}=1)",
    )
    p.add_argument(
        "--gather",
        action="store_true",
        help="after per-shard runs (e.g. a DVC matrix): verify every shard, write the "
        "stage-level outputs (data/<stage>/gathered) and metrics/<stage>.json",
    )
    return p


def _print_graph() -> None:
    stages = all_stages()
    width = max((len(n) for n in stages), default=0)
    print("dexforge stage graph (run order):")
    for name, cls in stages.items():
        reads = ", ".join(cls.inputs) or "-"
        print(f"  {name:<{width}}  reads: {reads}")
        print(f"  {'':<{width}}  writes: data/{name}/shard-*/  {cls.outputs}")
        if cls.summary:
            print(f"  {'':<{width}}  {cls.summary}")


def run(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    if args.traceback:
        os.environ[DEBUG_ENV] = "1"  # also seen by worker processes started from here
    try:
        return _run(args, parser)
    except DexforgeError as exc:
        print(f"error: {exc}", file=sys.stderr)
        if debug_enabled():
            traceback.print_exc()
        return exc.exit_code
    except KeyboardInterrupt:
        print(
            "error: interrupted; completed shards are kept, partial work was discarded",
            file=sys.stderr,
        )
        return 130
    except Exception as exc:  # a bug or an unforeseen input: one line unless asked for more
        if debug_enabled():
            traceback.print_exc()
        where = traceback.extract_tb(exc.__traceback__)[-1]
        print(
            f"error: {type(exc).__name__}: {' '.join(str(exc).split())} "
            f"(at {Path(where.filename).name}:{where.lineno}; partial work was discarded; "
            f"rerun with --traceback or {DEBUG_ENV}=1 for the full traceback)",
            file=sys.stderr,
        )
        return 1


def _report_failures(reports: list[ShardReport], stage: str, strict: bool) -> int:
    """Prints the summary naming every failed item; the exit code (1 only when strict)."""
    lines = failure_lines(stage, [r.manifest for r in reports])
    for line in lines:
        print(line, file=sys.stderr)
    return 1 if (lines and strict) else 0


def _run(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    load_stage_package()
    if args.list:
        _print_graph()
        return 0
    if args.verify:
        manifests = artifacts.verify_tree(Path(args.verify))
        for m in manifests:
            print(
                f"ok {m['stage']} shard {m['shard']['index']}/{m['shard']['count']} "
                f"{m['artifact_id']} files={len(m['files'])} counts={json.dumps(m['counts'])}"
            )
        return 0
    if not args.name:
        parser.error("a stage name is required (or --list / --verify PATH)")
    module = stage_module(args.name)  # the name checked, nothing imported yet
    if args.describe:
        stage_cls = get_stage(args.name)
        print(f"{args.name}: {stage_cls.summary}")
        print("\n".join(describe_config(stage_cls.config)))
        return 0
    root = repo_root()
    params_path = args.params or root / "params.yaml"
    sections = load_params(params_path, args.profile)
    known = stage_names()
    unknown = sorted(set(sections) - set(known))
    if unknown:
        from pipeline.errors import ConfigError

        raise ConfigError(
            f"{params_path}: unknown section '{unknown[0]}'; valid sections: " + ", ".join(known)
        )
    sections = apply_overrides(sections, args.overrides, known)
    load_configs(sections, known)  # validate every section before any work
    spec = RunSpec(
        stage=args.name,
        sections=sections,
        data_root=(args.data or root / "data").resolve(),
        repo_root=root,
        shard=args.shard,
        num_shards=args.num_shards,
        force=args.force,
        metrics_dir=root / "metrics" if args.data is None else None,
    )
    if args.gather:
        gather_stage(spec)
        return 0
    with make_executor(args.executor, args.workers, args.address) as executor:
        executor.warm([module])  # workers import the stage while this process does
        reports = run_stage(spec, executor)
    return _report_failures(reports, args.name, args.strict)
