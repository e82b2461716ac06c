"""Typed configuration: params.yaml sections loaded into validated frozen dataclasses.

``params.yaml`` holds one top-level section per stage (the ``default`` profile, which is what
``dvc repro`` runs) and an optional ``profiles`` mapping whose entries override keys of those
sections (for example ``full``, the paper-scale settings)::

    decompose:
      threshold: 0.05
    profiles:
      full:
        decompose: {threshold: 0.03}

Each stage declares a frozen dataclass. Field types come from the annotations (``int``,
``float``, ``bool``, ``str``, ``tuple[T, ...]``, ``Literal[...]``, nested dataclasses,
``dict[str, T]``); ranges and choices from field metadata::

    threshold: float = field(default=0.05, metadata={"help": "CoACD concavity", "range": (0.01, 1)})

Unknown keys, wrong types and out-of-range values raise :class:`ConfigError` naming the key.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from pipeline.errors import ConfigError

__all__ = [
    "ConfigError",
    "param",
    "check_metadata",
    "build_config",
    "config_to_dict",
    "load_params",
    "apply_overrides",
    "parse_override",
    "params_hash",
    "describe_config",
]

PROFILES_KEY = "profiles"


def param(default: Any, help: str, **meta: Any) -> Any:
    """A config field with a default, its help text and validation metadata.

    Args:
        default: the default value; lists, dicts and dataclass instances get a factory.
        help: one line of documentation (shown by ``--describe``).
        **meta: ``range=(lo, hi)`` and/or ``choices=(...)``.
    """
    metadata = {"help": help, **meta}
    if isinstance(default, list | dict) or dataclasses.is_dataclass(default):
        value = default
        return dataclasses.field(default_factory=lambda: value, metadata=metadata)
    return dataclasses.field(default=default, metadata=metadata)


def check_metadata(cfg: Any, section: str, error: type[Exception] = ValueError) -> None:
    """Checks every field's ``choices`` and numeric ``range`` (tuples element by element).

    For dataclasses built directly in code (``build_config`` checks the same for params files).

    Raises:
        error: naming ``section.field``, the value and what is valid.
    """
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        items = value if isinstance(value, tuple) else (value,)
        choices = f.metadata.get("choices")
        if choices is not None and any(v not in choices for v in items):
            raise error(f"{section}.{f.name}={value!r} is invalid; valid values: {tuple(choices)}")
        lo_hi = f.metadata.get("range")
        if lo_hi is None:
            continue
        lo, hi = lo_hi
        for v in items:
            if isinstance(v, int | float) and not isinstance(v, bool):
                if (lo is not None and v < lo) or (hi is not None and v > hi):
                    raise error(f"{section}.{f.name}={value!r} is out of range [{lo}, {hi}]")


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


def build_config(cls: type, raw: Mapping[str, Any] | None, section: str) -> Any:
    """Validates a raw mapping against a frozen dataclass and builds it.

    Args:
        cls: the dataclass type.
        raw: values from params.yaml (missing keys take the field defaults).
        section: the dotted name used in error messages (e.g. ``decompose``).
    """
    raw = dict(raw or {})
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(raw) - set(fields))
    if unknown:
        raise ConfigError(
            f"unknown key '{section}.{unknown[0]}'; valid keys in '{section}': "
            + ", ".join(sorted(fields))
        )
    hints = typing.get_type_hints(cls)
    values = {}
    for name, value in raw.items():
        key = f"{section}.{name}"
        values[name] = _check_value(hints[name], value, key, fields[name].metadata)
    try:
        return cls(**values)
    except ConfigError:
        raise
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{section}: {exc}") from None


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", str(tp).replace("typing.", ""))


def _check_value(tp: Any, value: Any, key: str, meta: Mapping[str, Any]) -> Any:
    value = _coerce(tp, value, key)
    if "choices" in meta:
        choices = tuple(meta["choices"])
        items = value if isinstance(value, tuple) else (value,)
        for item in items:
            if item not in choices:
                raise ConfigError(
                    f"{key}: {item!r} is not valid; valid values: "
                    + ", ".join(repr(c) for c in choices)
                )
    if "range" in meta:
        lo, hi = meta["range"]
        items = value if isinstance(value, tuple) else (value,)
        for item in items:
            if (lo is not None and item < lo) or (hi is not None and item > hi):
                raise ConfigError(f"{key}: {item!r} is out of range; valid range: [{lo}, {hi}]")
    return value


def _coerce(tp: Any, value: Any, key: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        errors = []
        if value is None and type(None) in args:
            return None
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _coerce(arg, value, key)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[0] if errors else f"{key}: invalid value {value!r}")
    if origin is typing.Literal:
        if value not in args:
            raise ConfigError(
                f"{key}: {value!r} is not valid; valid values: " + ", ".join(repr(a) for a in args)
            )
        return value
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, Mapping):
            raise ConfigError(f"{key}: expected a mapping, got {type(value).__name__}")
        return build_config(tp, value, key)
    if origin is tuple or tp is tuple:
        if isinstance(value, tuple | list):
            seq = list(value)
        else:
            raise ConfigError(f"{key}: expected a list, got {type(value).__name__} {value!r}")
        if args and len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(args[0], v, f"{key}[{i}]") for i, v in enumerate(seq))
        if args:
            if len(seq) != len(args):
                raise ConfigError(f"{key}: expected {len(args)} values, got {len(seq)}")
            pairs = enumerate(zip(args, seq, strict=True))
            return tuple(_coerce(a, v, f"{key}[{i}]") for i, (a, v) in pairs)
        return tuple(seq)
    if origin in (dict, Mapping) or tp is dict:
        if not isinstance(value, Mapping):
            raise ConfigError(f"{key}: expected a mapping, got {type(value).__name__}")
        vt = args[1] if len(args) == 2 else Any
        return types.MappingProxyType(
            {str(k): _coerce(vt, v, f"{key}.{k}") for k, v in value.items()}
        )
    if tp is bool:
        if isinstance(value, bool):
            return value
        raise ConfigError(f"{key}: expected true or false, got {value!r}")
    if tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        if isinstance(value, float) and value.is_integer():
            return int(value)
        raise ConfigError(f"{key}: expected an integer, got {value!r}")
    if tp is float:
        if isinstance(value, int | float) and not isinstance(value, bool):
            return float(value)
        raise ConfigError(f"{key}: expected a number, got {value!r}")
    if tp is str:
        if isinstance(value, str):
            return value
        raise ConfigError(f"{key}: expected a string, got {value!r}")
    if isinstance(tp, type) and isinstance(value, tp):
        return value
    raise ConfigError(f"{key}: cannot read {value!r} as {_type_name(tp)}")


def config_to_dict(cfg: Any) -> Any:
    """A JSON-ready plain representation of a (nested) config dataclass."""
    if dataclasses.is_dataclass(cfg) and not isinstance(cfg, type):
        return {f.name: config_to_dict(getattr(cfg, f.name)) for f in dataclasses.fields(cfg)}
    if isinstance(cfg, Mapping):
        return {str(k): config_to_dict(v) for k, v in cfg.items()}
    if isinstance(cfg, tuple | list):
        return [config_to_dict(v) for v in cfg]
    return cfg


def params_hash(sections: Mapping[str, Any]) -> str:
    """sha256 of the canonical JSON of {section: config}; stable across runs and machines."""
    plain = {name: config_to_dict(cfg) for name, cfg in sorted(sections.items())}
    text = json.dumps(plain, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def describe_config(cls: type, indent: str = "  ") -> list[str]:
    """Lines documenting each field of a config dataclass: name, type, default, help."""
    lines = []
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        default = f.default
        if default is dataclasses.MISSING and f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
        extra = ""
        if "range" in f.metadata:
            extra = f" range {list(f.metadata['range'])}"
        if "choices" in f.metadata:
            extra = f" one of {list(f.metadata['choices'])}"
        help_text = f.metadata.get("help", "")
        tname = _type_name(hints[f.name])
        if dataclasses.is_dataclass(default):
            lines.append(f"{indent}{f.name}: {tname}  {help_text}")
            lines.extend(describe_config(type(default), indent + "  "))
        else:
            lines.append(f"{indent}{f.name}: {tname} = {default!r}{extra}  {help_text}".rstrip())
    return lines
