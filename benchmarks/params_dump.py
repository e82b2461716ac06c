"""Dump every stage's resolved config and params hash under every profile of params.yaml.

Run before and after a change to the config classes: the output must be byte-identical
(``diff``), so no resolved setting and no artifact id moved::

    python -m benchmarks.params_dump > /tmp/before.json
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import yaml

from pipeline.config import config_to_dict, load_params
from pipeline.registry import all_stages, load_stage_package
from pipeline.upstream import load_configs, stage_params_hash


def dump(params: Path) -> dict:
    """{profile: {stage: {"hash": params hash, "config": resolved config dict}}}."""
    load_stage_package()
    names = list(all_stages())
    profiles = ["default", *sorted((yaml.safe_load(params.read_text()) or {}).get("profiles", {}))]
    out = {}
    for profile in profiles:
        configs = load_configs(load_params(params, profile), names)
        out[profile] = {
            n: {"hash": stage_params_hash(n, configs), "config": config_to_dict(configs[n])}
            for n in names
        }
    return out


if __name__ == "__main__":
    path = Path(sys.argv[1]) if len(sys.argv) > 1 else Path("params.yaml")
    print(json.dumps(dump(path), indent=1, sort_keys=True, default=str))
