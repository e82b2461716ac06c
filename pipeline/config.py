"""Typed configuration: params.yaml sections loaded into validated frozen dataclasses.

``params.yaml`` holds one top-level section per stage (the ``default`` profile, which is what
``dvc repro`` runs) and an optional ``profiles`` mapping whose entries override keys of those
sections (for example ``full``, the paper-scale settings)::

    decompose:
      threshold: 0.05
    profiles:
      full:
        decompose: {threshold: 0.03}

Each stage declares a config class (:mod:`pipeline.schema`: a frozen dataclass deriving from
``Validated``, fields declared with ``param``), re-exported here. Unknown keys, wrong types and
out-of-range values raise :class:`ConfigError` naming the key.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from pipeline.errors import ConfigError
from pipeline.schema import Validated, build_config, config_to_dict, describe_config, param

__all__ = [
    "ConfigError",
    "Validated",
    "param",
    "build_config",
    "config_to_dict",
    "load_params",
    "apply_overrides",
    "parse_override",
    "params_hash",
    "describe_config",
]

PROFILES_KEY = "profiles"


class UniqueKeyLoader(yaml.SafeLoader):
    """The safe YAML loader, refusing a mapping that repeats a key (at any depth): plain YAML
    keeps the last value silently, so a duplicated section or key would hide a setting."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict:
        seen: dict[Any, int] = {}
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            line = key_node.start_mark.line + 1
            try:
                first = seen.get(key)
                seen.setdefault(key, line)
            except TypeError:  # an unhashable key: the base class reports it
                continue
            if first is not None:
                raise ConfigError(
                    f"duplicate key '{key}' on line {line} (first on line {first}); "
                    "each key may appear once per mapping"
                )
        return super().construct_mapping(node, deep=deep)


def load_params(path: Path, profile: str = "default") -> dict[str, dict[str, Any]]:
    """Reads a params file and applies a profile.

    Args:
        path: the params.yaml file.
        profile: ``default`` (the top-level sections as written) or a name under ``profiles``.

    Returns:
        A mapping section name -> raw dict of values (not yet validated).
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"params file not found: {path}")
    try:
        raw = yaml.load(path.read_text(), Loader=UniqueKeyLoader) or {}
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None
    except yaml.YAMLError as exc:
        first = str(exc).splitlines()[0]
        raise ConfigError(f"{path}: not valid YAML ({first})") from None
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: the top level must be a mapping of stage sections")
    profiles = raw.pop(PROFILES_KEY, {}) or {}
    if not isinstance(profiles, dict):
        raise ConfigError(
            f"{path}: '{PROFILES_KEY}' must be a mapping of profile names to section overrides, "
            f"got {type(profiles).__name__}"
        )
    sections: dict[str, dict[str, Any]] = {}
    for name, body in raw.items():
        if body is None:
            body = {}
        if not isinstance(body, dict):
            raise ConfigError(
                f"{path}: section '{name}' must be a mapping, got {type(body).__name__}"
            )
        sections[name] = dict(body)
    if profile == "default":
        return sections
    valid = ["default", *sorted(profiles)]
    if profile not in profiles:
        raise ConfigError(f"unknown profile '{profile}'; valid profiles: {', '.join(valid)}")
    overrides = profiles[profile] or {}
    if not isinstance(overrides, dict):
        raise ConfigError(
            f"{path}: profile '{profile}' must be a mapping of sections "
            f"({PROFILES_KEY}.{profile}.<section>: {{key: value}}), got {type(overrides).__name__}"
        )
    for name, body in overrides.items():
        if not isinstance(body, dict):
            raise ConfigError(
                f"{path}: {PROFILES_KEY}.{profile}.{name} must be a mapping, "
                f"got {type(body).__name__}"
            )
        sections[name] = _deep_merge(sections.get(name, {}), body)
    return sections


def _deep_merge(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _deep_merge(out[key], value)
        else:
            out[key] = value
    return out


def parse_override(text: str) -> tuple[list[str], Any]:
    """Parses ``section.key=value`` (value in YAML syntax) into (path, value)."""
    if "=" not in text:
        raise ConfigError(f"--set expects section.key=value, got '{text}'")
    dotted, _, value_text = text.partition("=")
    path = [p for p in dotted.strip().split(".") if p]
    if len(path) < 2:
        raise ConfigError(f"--set expects section.key=value, got '{text}'")
    try:
        value = yaml.safe_load(value_text) if value_text.strip() else ""
    except yaml.YAMLError:
        value = value_text
    return path, value


def apply_overrides(
    sections: dict[str, dict[str, Any]], overrides: list[str], known_sections: list[str]
) -> dict[str, dict[str, Any]]:
    """Applies ``--set section.key=value`` overrides; the section must be a known stage."""
    out = {k: dict(v) for k, v in sections.items()}
    for text in overrides:
        path, value = parse_override(text)
        if path[0] not in known_sections:
            raise ConfigError(
                f"--set {text}: unknown section '{path[0]}'; valid sections: "
                + ", ".join(sorted(known_sections))
            )
        node = out.setdefault(path[0], {})
        for key in path[1:-1]:
            child = node.get(key)
            if not isinstance(child, dict):
                child = {}
                node[key] = child
            node = child
        node[path[-1]] = value
    return out


def params_hash(sections: Mapping[str, Any]) -> str:
    """sha256 of the canonical JSON of {section: config}; stable across runs and machines."""
    plain = {name: config_to_dict(cfg) for name, cfg in sorted(sections.items())}
    text = json.dumps(plain, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()
