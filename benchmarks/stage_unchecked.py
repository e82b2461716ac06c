"""Run a pipeline stage over an upstream made at other code or params (out-of-band experiments).

The same command line as ``python -m pipeline.stage``, except that the upstream artifacts'
params hashes and shard counts are not checked against params.yaml: every ``shard-*`` directory
of an upstream stage is read, verified for integrity only. It exists for one kind of
experiment, a study upstream with one shard swapped (docs/experiments.md, "locked fingers":
the study run's artifacts with a retrained OpenMicrowave primitive linked in, then compose and
composite on its pairs). What it writes records the upstream it actually read (its artifact
ids), but it is not an artifact of one code version: never use it for a profile's own run.

Usage::

    python -m benchmarks.stage_unchecked compose --data /tmp/swap/data --profile study \\
        --set 'compose.task_b=[OpenMicrowave]' --set compose.num_shards=4 \\
        --set 'compose.kinds=[task_b]' --workers 2
"""

from __future__ import annotations

import sys

import pipeline.gather as gather
import pipeline.runner as runner
import pipeline.upstream as upstream
from pipeline import artifacts
from pipeline.registry import UpstreamView


def unchecked_upstream(name, cfg, data_root, expected_hash, check_gathered=True) -> UpstreamView:
    """:func:`pipeline.upstream.load_upstream` without the params-hash and shard-count checks."""
    root = data_root / name
    dirs = sorted(d for d in root.glob("shard-*") if d.is_dir())
    if not dirs:
        raise SystemExit(f"{root}: no shards; run that stage first")
    manifests = [artifacts.verify_shard(d) for d in dirs]
    gathered = root / upstream.GATHERED
    if check_gathered and gathered.exists():
        artifacts.verify_shard(gathered)
        return UpstreamView(name, tuple(dirs), tuple(manifests), cfg, gathered)
    return UpstreamView(name, tuple(dirs), tuple(manifests), cfg)


def install() -> None:
    """Swap the check out wherever the runner imported it."""
    for module in (runner, upstream, gather):
        module.load_upstream = unchecked_upstream


install()  # at import, so that a spawned worker process has it too

if __name__ == "__main__":
    from pipeline.stage import main

    sys.exit(main())
