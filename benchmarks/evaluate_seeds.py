"""Mean and spread of the evaluation over training seeds (issue 30: >= 3 seeds).

Evaluate once per training seed, each into its own data root, e.g.::

    for s in 0 1 2; do
      python -m pipeline.stage train --data /tmp/s$s --set train.seed=$s
      python -m pipeline.stage evaluate --data /tmp/s$s --set evaluate.split=test
    done
    python -m benchmarks.evaluate_seeds /tmp/s0 /tmp/s1 /tmp/s2 [--json out.json]

Each argument is a data root (its ``evaluate/shard-*``) or an evaluate artifact directory.
Prints the markdown table of :func:`stages.evaluate.seeds.spread_markdown`.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from stages.evaluate.reader import evaluation_records
from stages.evaluate.seeds import seed_spread, spread_markdown


def _shards(root: Path) -> list[Path]:
    base = root / "evaluate" if (root / "evaluate").is_dir() else root
    return sorted(base.glob("shard-*"))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("roots", nargs="+", type=Path, help="data roots, one per training seed")
    ap.add_argument("--json", type=Path, help="also write the spread as JSON here")
    args = ap.parse_args(argv)
    runs = {}
    for root in args.roots:
        shards = _shards(root)
        if not shards:
            print(f"error: {root}: no evaluate shards (shard-*) found", file=sys.stderr)
            return 2
        runs[str(root)] = evaluation_records(shards)
    try:
        spread = seed_spread(runs)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(spread_markdown(spread), end="")
    if args.json:
        args.json.write_text(json.dumps(spread, indent=2, sort_keys=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
