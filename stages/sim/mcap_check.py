"""Read-back check of an episode MCAP file written by :mod:`stages.sim.mcap_writer`.

:func:`check_mcap` opens a file with the ``mcap`` reader and verifies what Foxglove needs to show
it: an indexed summary with statistics, a known schema and encoding on every channel
(``foxglove.*`` protobuf or JSON with a ``jsonschema``), message counts that match the statistics,
non-decreasing log times per channel, every message decodable against its own schema (JSON fields
against the declared properties), ``/tf`` header stamps equal to log times, and every frame id that
a ``foxglove.SceneUpdate`` entity uses reachable from the world frame through ``/tf`` at the
message's time.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

from mcap.exceptions import McapError
from mcap.reader import make_reader

from stages.sim.mcap_proto import ProtoDecodeError, decode_message, parse_descriptor_set

__all__ = ["ChannelSummary", "McapCheckError", "McapReport", "check_mcap"]

_ENCODINGS = {("protobuf", "protobuf"), ("jsonschema", "json")}
_JSON_TYPES = {
    "number": (int, float),
    "integer": (int,),
    "boolean": (bool,),
    "string": (str,),
    "object": (dict,),
    "array": (list,),
}


class McapCheckError(ValueError):
    """An MCAP file that fails the episode-log check; the message says what and where."""


class ChannelSummary(NamedTuple):
    """One channel of a checked file."""

    schema_name: str
    schema_encoding: str
    message_encoding: str
    message_count: int


class McapReport(NamedTuple):
    """What :func:`check_mcap` found in a file that passed."""

    path: str
    size_bytes: int
    channels: dict[str, ChannelSummary]  # topic -> summary
    metadata: dict[str, dict[str, str]]  # record name -> key/values
    frame_ids: tuple[str, ...]  # every child frame published on foxglove.FrameTransforms
    compression: frozenset[str]  # chunk compressions, e.g. {"zstd"}
    message_count: int
    start_time: float  # [s]
    end_time: float  # [s]


def _fail(path: Path, what: str) -> McapCheckError:
    return McapCheckError(f"{path}: {what}")


def _check_json(value: Any, schema: dict[str, Any], where: str) -> None:
    """Checks ``value`` against the subset of JSON Schema the writer declares."""
    kind = schema.get("type")
    if kind is None:
        return
    if value is None and kind == "number":  # non-finite numbers are written as null
        return
    allowed = _JSON_TYPES.get(kind)
    if allowed is None:
        raise McapCheckError(f"{where}: unsupported schema type {kind!r}")
    if not isinstance(value, allowed) or (
        kind in ("number", "integer") and isinstance(value, bool)
    ):
        raise McapCheckError(f"{where}: expected {kind}, got {type(value).__name__}")
    if kind == "object":
        props = schema.get("properties", {})
        other = schema.get("additionalProperties")  # schema of fields not in props
        missing = set(schema.get("required", ())) - set(value)
        extra = set() if isinstance(other, dict) else set(value) - set(props)
        if missing or extra:
            raise McapCheckError(
                f"{where}: missing fields {sorted(missing)}, extra {sorted(extra)}"
            )
        for key, sub in value.items():
            _check_json(sub, props.get(key, other), f"{where}.{key}")
    elif kind == "array" and "items" in schema:
        for i, item in enumerate(value):
            _check_json(item, schema["items"], f"{where}[{i}]")


def _stamp_ns(stamp: dict[str, int] | None) -> int:
    stamp = stamp or {}
    return int(stamp.get("seconds", 0)) * 1_000_000_000 + int(stamp.get("nanos", 0))


def _reachable(frame: str, parents: dict[str, str], world: str) -> bool:
    seen = set()
    while frame != world:
        if frame in seen or frame not in parents:
            return False
        seen.add(frame)
        frame = parents[frame]
    return True


def _check_frames(
    path: Path,
    world: str,
    tf_events: list[tuple[int, list[tuple[str, str]]]],
    scene_events: list[tuple[int, str, str, str]],
) -> None:
    """Every entity frame reachable from ``world`` using transforms logged at or before it."""
    tf_events.sort(key=lambda e: e[0])
    scene_events.sort(key=lambda e: e[0])
    parents: dict[str, str] = {}
    i = 0
    for t_ns, topic, entity, frame in scene_events:
        while i < len(tf_events) and tf_events[i][0] <= t_ns:
            parents.update({child: parent for parent, child in tf_events[i][1]})
            i += 1
        if not _reachable(frame, parents, world):
            known = ", ".join(sorted(parents)[:12]) or "none"
            raise _fail(
                path,
                f"frame {frame!r} of {topic} entity {entity!r} at t={t_ns * 1e-9:.6f} s is not "
                f"reachable from {world!r} through /tf (frames known then: {known})",
            )


def check_mcap(
    path: str | os.PathLike[str],
    *,
    world_frame: str = "world",
    require_topics: Sequence[str] = (),
    require_metadata: Sequence[str] = (),
) -> McapReport:
    """Reads an episode MCAP back and checks it (see the module docstring).

    Args:
        path: the ``.mcap`` file.
        world_frame: the root frame SceneUpdate entities must be reachable from.
        require_topics: topics that must be present with at least one message.
        require_metadata: keys that the ``episode`` metadata record must hold.

    Returns:
        McapReport of the file.

    Raises:
        McapCheckError: the first problem found, naming the file, topic and time.
    """
    path = Path(path)
    if not path.is_file():
        raise McapCheckError(f"{path}: no such file")
    try:
        with path.open("rb") as stream:
            return _check_stream(path, stream, world_frame, require_topics, require_metadata)
    except (McapError, EOFError, OSError, AssertionError, ValueError, KeyError) as err:
        if isinstance(err, McapCheckError):
            raise
        raise _fail(path, f"unreadable MCAP ({type(err).__name__}: {err})") from err


def _check_stream(
    path: Path,
    stream: Any,
    world: str,
    require_topics: Sequence[str],
    require_metadata: Sequence[str],
) -> McapReport:
    reader = make_reader(stream)
    summary = reader.get_summary()
    if summary is None or summary.statistics is None:
        raise _fail(path, "no summary section with statistics (file not finished or not indexed)")
    stats = summary.statistics
    if stats.message_count and not summary.chunk_indexes:
        raise _fail(path, "messages are not in indexed chunks")
    channels: dict[int, tuple[str, Any]] = {}
    for cid, channel in summary.channels.items():
        schema = summary.schemas.get(channel.schema_id)
        if schema is None:
            raise _fail(path, f"channel {channel.topic} has no schema")
        pair = (schema.encoding, channel.message_encoding)
        if pair not in _ENCODINGS:
            raise _fail(path, f"channel {channel.topic}: encoding {pair} not one of {_ENCODINGS}")
        if schema.encoding == "protobuf":
            if not schema.name.startswith("foxglove."):
                raise _fail(
                    path, f"channel {channel.topic}: schema {schema.name} is not foxglove.*"
                )
            decoder: Any = parse_descriptor_set(schema.data)
        else:
            decoder = json.loads(schema.data) if schema.data else {}
            if decoder.get("type") != "object":
                raise _fail(path, f"channel {channel.topic}: jsonschema is not an object schema")
        channels[cid] = (schema.name, decoder)

    counts = dict.fromkeys(channels, 0)
    last = dict.fromkeys(channels, -1)
    tf_events: list[tuple[int, list[tuple[str, str]]]] = []
    scene_events: list[tuple[int, str, str, str]] = []
    frame_ids: set[str] = set()
    for _schema, channel, message in reader.iter_messages(log_time_order=False):
        name, decoder = channels[channel.id]
        t = message.log_time
        where = f"{channel.topic} message {counts[channel.id]} (t={t * 1e-9:.6f} s)"
        if t < last[channel.id]:
            raise _fail(path, f"{where}: log time goes back from {last[channel.id] * 1e-9:.6f} s")
        last[channel.id] = t
        counts[channel.id] += 1
        if channel.message_encoding == "json":
            try:
                value = json.loads(message.data)
            except ValueError as err:
                raise _fail(path, f"{where}: invalid JSON ({err})") from err
            try:
                _check_json(value, decoder, where)
            except McapCheckError as err:
                raise _fail(path, str(err)) from None
            continue
        try:
            decoded = decode_message(decoder, name, message.data)
        except ProtoDecodeError as err:
            raise _fail(path, f"{where}: does not decode as {name} ({err})") from err
        if name == "foxglove.FrameTransforms":
            pairs = []
            for tf in decoded.get("transforms", []):
                if _stamp_ns(tf.get("timestamp")) != t:
                    raise _fail(path, f"{where}: transform stamp differs from the log time")
                pairs.append((tf.get("parent_frame_id", ""), tf.get("child_frame_id", "")))
                frame_ids.add(pairs[-1][1])
            tf_events.append((t, pairs))
        elif name == "foxglove.SceneUpdate":
            for entity in decoded.get("entities", []):
                frame = entity.get("frame_id", "")
                scene_events.append((t, channel.topic, entity.get("id", ""), frame))

    for cid, count in counts.items():
        expected = stats.channel_message_counts.get(cid, 0)
        if count != expected:
            topic = summary.channels[cid].topic
            raise _fail(path, f"{topic}: read {count} messages, statistics say {expected}")
    _check_frames(path, world, tf_events, scene_events)

    by_topic = {
        summary.channels[cid].topic: ChannelSummary(
            channels[cid][0],
            summary.schemas[summary.channels[cid].schema_id].encoding,
            summary.channels[cid].message_encoding,
            counts[cid],
        )
        for cid in channels
    }
    for topic in require_topics:
        if by_topic.get(topic, ChannelSummary("", "", "", 0)).message_count == 0:
            raise _fail(path, f"required topic {topic} is missing or empty; has {sorted(by_topic)}")
    metadata = {record.name: dict(record.metadata) for record in reader.iter_metadata()}
    missing = [key for key in require_metadata if key not in metadata.get("episode", {})]
    if missing:
        raise _fail(
            path, f"episode metadata lacks {missing}; has {sorted(metadata.get('episode', {}))}"
        )
    return McapReport(
        path=str(path),
        size_bytes=path.stat().st_size,
        channels=by_topic,
        metadata=metadata,
        frame_ids=tuple(sorted(frame_ids)),
        compression=frozenset(ci.compression for ci in summary.chunk_indexes),
        message_count=sum(counts.values()),
        start_time=stats.message_start_time * 1e-9,
        end_time=stats.message_end_time * 1e-9,
    )
