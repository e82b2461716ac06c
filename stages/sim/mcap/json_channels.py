"""JSON channels with inferred JSON Schemas, for :mod:`stages.sim.mcap.writer`.

Foxglove's Plot panel picks fields from a channel's declared ``jsonschema``, so every topic gets a
schema inferred from its first message (numbers, booleans, strings, flat number lists, nested
objects); later messages must keep the same fields. Non-finite numbers are written as ``null``
(a gap in a plot) because JSON has no NaN. Numeric channels (the per-frame plot data) are
serialized by a fast path that writes numbers with 9 significant digits (exact for float32,
about 1e-9 relative for float64).
"""

from __future__ import annotations

import functools
import json
import math
import re
from collections.abc import Mapping
from typing import Any

import foxglove
import foxglove.channel
import numpy as np

__all__ = [
    "JsonChannelError",
    "JsonChannels",
    "numeric_message",
    "release_channel",
    "schema_for",
    "to_json",
]

_TOPIC = re.compile(r"^/[A-Za-z0-9_\-./]*[A-Za-z0-9_\-]$")
_NUMBER = {"type": "number"}
_FMT = "{:.9g}".format
_SCALARS = (float, int, np.floating, np.integer)


class JsonChannelError(ValueError):
    """A JSON message or topic that cannot be written."""


def _number(value: Any) -> float | None:
    x = float(value)
    return x if math.isfinite(x) else None


def to_json(value: Any, where: str) -> tuple[Any, Any]:
    """Converts a payload to JSON-ready values and a hashable field signature.

    Args:
        value: a number, bool, str, flat list/array of numbers or mapping of those.
        where: name used in error messages (topic and field path).

    Returns:
        (plain value, signature) where the signature is "number", "boolean", "string",
        "array" or a tuple of (key, signature) pairs.
    """
    if isinstance(value, Mapping):
        items, sig = {}, []
        for key, sub in value.items():
            if not isinstance(key, str) or not key:
                raise JsonChannelError(f"{where}: field names must be non-empty str, got {key!r}")
            items[key], s = to_json(sub, f"{where}.{key}")
            sig.append((key, s))
        return items, tuple(sig)
    if isinstance(value, bool | np.bool_):
        return bool(value), "boolean"
    if isinstance(value, _SCALARS):
        return _number(value), "number"
    if isinstance(value, str):
        return value, "string"
    if isinstance(value, list | tuple | np.ndarray):
        arr = np.asarray(value)
        if arr.ndim != 1 or not (arr.size == 0 or np.issubdtype(arr.dtype, np.number)):
            raise JsonChannelError(f"{where}: lists must be flat lists of numbers, got {arr.shape}")
        return [_number(x) for x in arr.astype(np.float64).tolist()], "array"
    raise JsonChannelError(
        f"{where}: unsupported value type {type(value).__name__}; "
        "use numbers, bools, strings, flat number lists or mappings"
    )


@functools.lru_cache(maxsize=1024)
def _template(keys: tuple[str, ...], lengths: tuple[int, ...], spec: str) -> str:
    """printf template of a numeric message; length -1 marks a scalar field."""
    parts = []
    for key, n in zip(keys, lengths, strict=True):
        value = spec if n < 0 else "[" + ",".join([spec] * n) + "]"
        parts.append(f"{json.dumps(key)}:{value}")
    return "{" + ",".join(parts) + "}"


def _number_text(x: float) -> str:
    return _FMT(x) if math.isfinite(x) else "null"


def numeric_message(payload: Mapping[str, Any], where: str) -> tuple[bytes, tuple]:
    """Serializes a flat {field: number or flat number list} message (fast path).

    Args:
        payload: the message; numbers and 1-D lists/arrays of numbers only.
        where: name used in error messages (the topic).

    Returns:
        (JSON bytes, signature as in :func:`to_json`).
    """
    keys, lengths, sig, flat = [], [], [], []
    for key, value in payload.items():
        if not isinstance(key, str) or not key:
            raise JsonChannelError(f"{where}: field names must be non-empty str, got {key!r}")
        kind = type(value)
        if kind is float or (isinstance(value, _SCALARS) and not isinstance(value, bool)):
            flat.append(float(value))
            lengths.append(-1)
            sig.append((key, "number"))
        elif kind is np.ndarray or kind is list or kind is tuple:
            arr = value if kind is np.ndarray else np.asarray(value)
            if arr.ndim != 1 or not (arr.size == 0 or arr.dtype.kind in "fiu"):
                raise JsonChannelError(
                    f"{where}.{key}: lists must be flat lists of numbers, got shape {arr.shape}"
                )
            flat.extend(arr.tolist() if arr.dtype.kind == "f" else arr.astype(float).tolist())
            lengths.append(arr.size)
            sig.append((key, "array"))
        else:
            raise JsonChannelError(
                f"{where}.{key}: numeric channels take numbers or flat number lists, "
                f"got {type(value).__name__}"
            )
        keys.append(key)
    # One sum finds any NaN/inf (an overflow to inf only sends us down the exact slow path).
    if math.isfinite(sum(flat)):
        text = _template(tuple(keys), tuple(lengths), "%.9g") % tuple(flat)
    else:
        text = _template(tuple(keys), tuple(lengths), "%s") % tuple(map(_number_text, flat))
    return text.encode(), tuple(sig)


def schema_for(signature: Any, title: str | None = None) -> dict[str, Any]:
    """JSON Schema for a signature from :func:`to_json`."""
    if isinstance(signature, tuple):
        schema: dict[str, Any] = {"type": "object"}
        if title:
            schema["title"] = title
        schema["properties"] = {key: schema_for(sub) for key, sub in signature}
        schema["required"] = [key for key, _ in signature]
        return schema
    if signature == "array":
        return {"type": "array", "items": dict(_NUMBER)}
    return {"type": signature}


class JsonChannels:
    """Lazily created JSON channels in one ``foxglove.Context``, one per topic.

    Args:
        reserved: topics that JSON messages may not use.
    """

    def __init__(self, reserved: tuple[str, ...] = ()) -> None:
        self.reserved = reserved
        self._channels: dict[str, foxglove.Channel] = {}
        self._signatures: dict[str, Any] = {}
        self._last_ns: dict[str, int] = {}

    @property
    def topics(self) -> tuple[str, ...]:
        """Topics written so far."""
        return tuple(self._channels)

    def write(
        self,
        context: foxglove.Context,
        topic: str,
        t_ns: int,
        payload: Mapping[str, Any],
        *,
        numbers_only: bool = False,
    ) -> None:
        """Writes one message at ``t_ns`` [ns]; creates the channel on first use."""
        if not isinstance(topic, str) or not _TOPIC.match(topic) or topic in self.reserved:
            raise JsonChannelError(
                f"topic {topic!r} must look like '/group/name' and not be one of {self.reserved}"
            )
        if not isinstance(payload, Mapping) or not payload:
            raise JsonChannelError(f"{topic}: payload must be a non-empty mapping of fields")
        if numbers_only:
            data, signature = numeric_message(payload, topic)
        else:
            plain, signature = to_json(payload, topic)
            data = json.dumps(plain, allow_nan=False, separators=(",", ":")).encode()
        channel = self._channels.get(topic)
        if channel is None:
            title = "dexforge" + topic.replace("/", ".")
            channel = foxglove.Channel(topic, schema=schema_for(signature, title), context=context)
            self._channels[topic] = channel
            self._signatures[topic] = signature
        elif signature != self._signatures[topic]:
            first = [key for key, _ in self._signatures[topic]]
            raise JsonChannelError(
                f"{topic}: fields {[key for key, _ in signature]} differ in name or type from the "
                f"first message's {first}"
            )
        if t_ns < self._last_ns.get(topic, -1):
            raise JsonChannelError(f"{topic}: time {t_ns} ns is before the previous message's")
        self._last_ns[topic] = t_ns
        channel.base.log(data, t_ns)

    def write_strings(
        self, context: foxglove.Context, topic: str, t_ns: int, values: Mapping[str, str]
    ) -> None:
        """Writes a {key: string} message whose keys may change between messages (metadata)."""
        channel = self._channels.get(topic)
        if channel is None:
            schema = {
                "type": "object",
                "title": "dexforge" + topic.replace("/", "."),
                "additionalProperties": {"type": "string"},
            }
            channel = foxglove.Channel(topic, schema=schema, context=context)
            self._channels[topic] = channel
        if t_ns < self._last_ns.get(topic, -1):
            raise JsonChannelError(f"{topic}: time {t_ns} ns is before the previous message's")
        self._last_ns[topic] = t_ns
        channel.base.log(json.dumps(dict(values), separators=(",", ":")).encode(), t_ns)

    def release(self) -> None:
        """Closes the channels (see :func:`release_channel`)."""
        for channel in self._channels.values():
            release_channel(channel)
        self._channels.clear()


def release_channel(channel: foxglove.Channel) -> None:
    """Closes a channel and drops it from the SDK's process-wide registry of Python channels,
    which would otherwise keep every channel of every episode a worker writes alive."""
    channel.close()
    registry = getattr(foxglove.channel, "_channels_by_id", None)
    if isinstance(registry, dict):
        registry.pop(channel.id(), None)
