"""``python -m pipeline.inspect ARTIFACT --episode N [-o FILE.mcap]``: export a stored episode.

The artifact's manifest names its stage and records the parameters it was made with; the
upstream artifacts it needs (to rebuild a scene, say) are verified like a stage run would, and
the stage's ``export_episode`` writes the file.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from pipeline import artifacts
from pipeline.config import build_config
from pipeline.errors import DexforgeError, UsageError
from pipeline.failures import debug_enabled
from pipeline.registry import get_config, get_stage, load_stage_package, upstream_closure
from pipeline.runner import load_upstream, stage_params_hash

__all__ = ["main", "export"]


def export(artifact: Path, episode: int, output: Path | None = None) -> Path:
    """Exports episode ``episode`` of a stage artifact (``data/<stage>`` or one shard dir)."""
    artifact = Path(artifact).resolve()
    manifests = artifacts.verify_tree(artifact)
    name = manifests[0]["stage"]
    stage_cls = get_stage(name)
    stage_root = artifact.parent if (artifact / artifacts.MANIFEST).is_file() else artifact
    data_root = stage_root.parent
    params = manifests[0]["params"]
    configs = {n: build_config(get_config(n), params.get(n), n) for n in upstream_closure(name)}
    upstream = {
        dep: load_upstream(dep, configs[dep], data_root, stage_params_hash(dep, configs))
        for dep in stage_cls.reads(configs[name])
    }
    shard_dirs = sorted(
        stage_root / artifacts.shard_dir_name(m["shard"]["index"]) for m in manifests
    )
    out = Path(output) if output else Path(f"{name}-episode-{episode}.mcap")
    return stage_cls().export_episode(shard_dirs, configs[name], upstream, episode, out)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m pipeline.inspect", description=__doc__)
    p.add_argument("artifact", type=Path, help="data/<stage> or one of its shard directories")
    p.add_argument(
        "--episode",
        type=int,
        required=True,
        help="episode position in the artifact (0-based, shards in order)",
    )
    p.add_argument("-o", "--output", type=Path, default=None, help="output .mcap file")
    args = p.parse_args(argv)
    try:
        load_stage_package()
        if args.episode < 0:
            raise UsageError(f"--episode must be >= 0, got {args.episode}")
        path = export(args.artifact, args.episode, args.output)
    except DexforgeError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return exc.exit_code
    except Exception as exc:  # unforeseen: one line (DEXFORGE_DEBUG=1: the full traceback)
        if debug_enabled():
            raise
        print(f"error: {type(exc).__name__}: {' '.join(str(exc).split())}", file=sys.stderr)
        return 1
    print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
