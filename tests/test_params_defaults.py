"""The config dataclasses' defaults are params.yaml's default profile (one source per setting):
``python -m pipeline.stage NAME --describe`` shows the values ``dvc repro`` runs."""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import pytest
import yaml

from pipeline.config import build_config, config_to_dict, load_params
from pipeline.registry import all_stages, load_stage_package

REPO = Path(__file__).resolve().parents[1]


def _differences(code: Any, params: Any, key: str) -> Iterator[str]:
    if isinstance(code, Mapping) and isinstance(params, Mapping):
        for name in sorted(set(code) | set(params)):
            yield from _differences(code.get(name), params.get(name), f"{key}.{name}")
    elif code != params:
        yield f"{key}: code default {code!r}, params.yaml {params!r}"


def default_profile_differences(params_file: Path) -> list[str]:
    """``stage.key: code default X, params.yaml Y`` for every setting where they differ."""
    load_stage_package()
    sections = load_params(params_file)
    out = []
    for name, stage in all_stages().items():
        resolved = build_config(stage.config, sections.get(name), name)
        out += _differences(config_to_dict(stage.config()), config_to_dict(resolved), name)
    return out


def test_code_defaults_are_the_default_profile():
    problems = default_profile_differences(REPO / "params.yaml")
    assert not problems, "\n".join(problems)


@pytest.mark.parametrize(
    ("section", "key", "value", "shown"),
    [
        ("evaluate", "temperature", 1.0, "evaluate.temperature: code default 0.0, params.yaml 1.0"),
        ("train", "tafonet", {"steps": 7}, "train.tafonet.steps: code default 600, params.yaml 7"),
        ("decompose", "scales", [], "decompose.scales: code default [1.25], params.yaml []"),
    ],
)
def test_a_params_value_other_than_the_code_default_is_named(tmp_path, section, key, value, shown):
    raw = yaml.safe_load((REPO / "params.yaml").read_text())
    body = raw[section][key]
    raw[section][key] = {**body, **value} if isinstance(value, dict) else value
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(raw))
    assert default_profile_differences(path) == [shown]
