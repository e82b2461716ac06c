"""Config classes and the one validator behind them (stage configs, policy configs, hand specs).

A config class is a frozen dataclass deriving from :class:`Validated`. Field types come from the
annotations (``int``, ``float``, ``bool``, ``str``, ``tuple[T, ...]``, ``tuple[A, B]``,
``Literal[...]``, nested config classes, ``dict[str, T]``, ``T | None``); ranges and choices from
the field's metadata, given with :func:`param`::

    @dataclass(frozen=True)
    class DecomposeConfig(Validated, section="decompose"):
        threshold: float = param(0.05, "CoACD concavity threshold.", range=(0.01, 1.0))

Two entry points share one checker (:func:`check_value`), so a value is judged the same way
wherever it comes from:

- :func:`build_config` reads a raw mapping (params.yaml, a checkpoint's JSON, a hand.yaml):
  unknown keys are refused, values are checked and converted (a YAML list becomes a tuple, an
  integer a float where a float is declared, a mapping the nested config);
- constructing the class in code (``DecomposeConfig(threshold=2.0)``, ``dataclasses.replace``)
  checks every field the same way in ``__post_init__`` (without converting, so a value's type
  is what the caller gave), then runs the class's own cross-field :meth:`Validated.check`.

Every error is one line naming the dotted key, the value and what is valid, raised as the
class's error type (``error=`` in the class statement; :class:`ConfigError` for params).
"""

from __future__ import annotations

import dataclasses
import functools
import types
import typing
from collections.abc import Mapping
from typing import Any, ClassVar

from pipeline.errors import ConfigError

__all__ = [
    "FrozenMapping",
    "Validated",
    "build_config",
    "check_value",
    "config_to_dict",
    "describe_config",
    "param",
    "required",
    "retuned",
    "shared",
]


def param(default: Any, help: str, **meta: Any) -> Any:
    """A config field with a default, its help text and validation metadata.

    Args:
        default: the default value; lists, dicts and dataclass instances get a factory.
        help: one line saying what the setting does (shown by ``--describe``).
        **meta: ``range=(lo, hi)`` (either may be None: unbounded) and/or ``choices=(...)``;
            for a tuple they hold for every element.
    """
    metadata = {"help": help, **meta}
    if isinstance(default, list | dict) or dataclasses.is_dataclass(default):
        value = default
        return dataclasses.field(default_factory=lambda: value, metadata=metadata)
    return dataclasses.field(default=default, metadata=metadata)


def required(help: str, **meta: Any) -> Any:
    """A config field without a default (a raw mapping must give it), its help and metadata."""
    return dataclasses.field(metadata={"help": help, **meta})


def shared(cls: type, name: str) -> Any:
    """Field ``name`` of config class ``cls`` as it is there (default, help and range), for a
    class that carries the same setting under its own name: one source for both."""
    f = next(f for f in dataclasses.fields(cls) if f.name == name)
    if f.default_factory is not dataclasses.MISSING:
        return param(f.default_factory(), **f.metadata)
    return param(f.default, **f.metadata)


def retuned(cls: type, name: str, default: Any) -> Any:
    """Field ``name`` of config class ``cls`` (its help and range) with another default: the same
    setting used in another place, e.g. a model's optimizer steps in its train section."""
    f = next(f for f in dataclasses.fields(cls) if f.name == name)
    return param(default, **f.metadata)


class Validated:
    """Base of every config class: a directly built instance is checked like a parsed one.

    Class keywords: ``section`` (the name in error messages; default: the class name) and
    ``error`` (the exception type raised; default: ``ValueError``).
    """

    _section: ClassVar[str] = ""
    _error: ClassVar[type[Exception]] = ValueError

    def __init_subclass__(
        cls, section: str | None = None, error: type[Exception] | None = None, **kw: Any
    ) -> None:
        super().__init_subclass__(**kw)
        cls._section = section or cls.__name__
        if error is not None:
            cls._error = error

    def __post_init__(self) -> None:
        cls = type(self)
        hints = _hints(cls)
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            key = f"{cls._section}.{f.name}"
            try:
                check_value(hints[f.name], getattr(self, f.name), key, f.metadata)
            except ConfigError as exc:
                raise cls._error(str(exc)) from None
        self.check()

    def check(self) -> None:
        """Cross-field constraints; raise the class's error type naming the keys."""


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def build_config(
    cls: type, raw: Mapping[str, Any] | None, section: str, error: type[Exception] = ConfigError
) -> Any:
    """Validates a raw mapping against a config class and builds it.

    Args:
        cls: the config dataclass.
        raw: raw values (missing keys take the field defaults).
        section: the dotted name used in error messages (e.g. ``decompose``).
        error: the exception type raised (a subclass of ``Exception`` taking one message).
    """
    try:
        return _build(cls, raw, section)
    except ConfigError as exc:
        if error is ConfigError:
            raise
        raise error(str(exc)) from None


def _build(cls: type, raw: Mapping[str, Any] | None, section: str) -> Any:
    if raw is not None and not isinstance(raw, Mapping):
        raise ConfigError(f"{section}: expected a mapping, got {type(raw).__name__}")
    raw = dict(raw or {})
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(raw) - set(fields))
    if unknown:
        where = f" in '{section}'" if section else ""
        raise ConfigError(
            f"unknown key '{_join(section, unknown[0])}'; valid keys{where}: "
            + ", ".join(sorted(fields))
        )
    missing = [n for n, f in fields.items() if n not in raw and _is_required(f)]
    if missing:
        raise ConfigError(f"missing required key '{_join(section, missing[0])}'")
    hints = _hints(cls)
    values = {}
    for name, value in raw.items():
        values[name] = check_value(hints[name], value, _join(section, name), fields[name].metadata)
    try:
        return cls(**values)
    except ConfigError:
        raise
    except (TypeError, ValueError) as exc:
        text = str(exc)
        raise ConfigError(text if text.startswith(section) else f"{section}: {text}") from None


def _join(section: str, name: str) -> str:
    return f"{section}.{name}" if section else name


def _is_required(f: dataclasses.Field) -> bool:
    return f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", str(tp).replace("typing.", ""))


def check_value(tp: Any, value: Any, key: str, meta: Mapping[str, Any]) -> Any:
    """``value`` checked against type ``tp`` and the field metadata ``meta`` (choices, range).

    Returns:
        The value converted to the declared type (list -> tuple, int -> float, mapping ->
        nested config).

    Raises:
        ConfigError: one line naming ``key``, the value and what is valid.
    """
    value = _coerce(tp, value, key)
    items = value if isinstance(value, tuple) else (value,)
    if "choices" in meta:
        choices = tuple(meta["choices"])
        for item in items:
            if item not in choices:
                raise ConfigError(
                    f"{key}: {item!r} is not valid; valid values: "
                    + ", ".join(repr(c) for c in choices)
                )
    if "range" in meta:
        lo, hi = meta["range"]
        for item in items:
            if not isinstance(item, int | float) or isinstance(item, bool):
                continue
            if (lo is not None and item < lo) or (hi is not None and item > hi):
                raise ConfigError(f"{key}: {item!r} is out of range; valid range: [{lo}, {hi}]")
    return value


class FrozenMapping(Mapping):
    """A read-only mapping (a ``dict[str, T]`` field's value) that pickles, so that a config
    holding one reaches a worker process (``types.MappingProxyType`` does not pickle)."""

    __slots__ = ("_items",)

    def __init__(self, items: Mapping[str, Any] = ()) -> None:
        object.__setattr__(self, "_items", dict(items))

    def __getitem__(self, key: str) -> Any:
        return self._items[key]

    def __iter__(self):
        return iter(self._items)

    def __len__(self) -> int:
        return len(self._items)

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError(f"{type(self).__name__} is read-only")

    def __reduce__(self):
        return (FrozenMapping, (self._items,))

    def __hash__(self) -> int:
        return hash(tuple(sorted(self._items.items())))

    def __repr__(self) -> str:
        return repr(self._items)


def _coerce(tp: Any, value: Any, key: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        return _coerce_union(args, value, key)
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
        return _build(tp, value, key)
    if origin is tuple or tp is tuple:
        return _coerce_tuple(args, value, key)
    if origin in (dict, Mapping) or tp is dict:
        if not isinstance(value, Mapping):
            raise ConfigError(f"{key}: expected a mapping, got {type(value).__name__}")
        vt = args[1] if len(args) == 2 else Any
        return FrozenMapping({str(k): _coerce(vt, v, f"{key}.{k}") for k, v in value.items()})
    return _coerce_scalar(tp, value, key)


def _coerce_union(args: tuple[Any, ...], value: Any, key: str) -> Any:
    if value is None and type(None) in args:
        return None
    errors = []
    for arg in args:
        if arg is type(None):
            continue
        try:
            return _coerce(arg, value, key)
        except ConfigError as exc:
            errors.append(str(exc))
    raise ConfigError(errors[0] if errors else f"{key}: invalid value {value!r}")


def _coerce_tuple(args: tuple[Any, ...], value: Any, key: str) -> tuple:
    if not isinstance(value, tuple | list):
        raise ConfigError(f"{key}: expected a list, got {type(value).__name__} {value!r}")
    seq = list(value)
    if args and len(args) == 2 and args[1] is Ellipsis:
        return tuple(_coerce(args[0], v, f"{key}[{i}]") for i, v in enumerate(seq))
    if args:
        if len(seq) != len(args):
            raise ConfigError(f"{key}: expected {len(args)} values, got {len(seq)}")
        pairs = enumerate(zip(args, seq, strict=True))
        return tuple(_coerce(a, v, f"{key}[{i}]") for i, (a, v) in pairs)
    return tuple(seq)


def _coerce_scalar(tp: Any, value: Any, key: str) -> Any:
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


def describe_config(cls: type, indent: str = "  ") -> list[str]:
    """Lines documenting each field of a config dataclass: name, type, default, help."""
    lines = []
    hints = _hints(cls)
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
