"""Read-back checks of the MCAP episode logs dexforge writes (a test helper, not a test module).

:func:`check_episode` verifies a file in three layers, each with a kept library where one exists:

1. container structure: ``pymcap-cli``'s doctor (:func:`pymcap_cli.doctor.McapDoctor`), with a
   missing summary, statistics or index and log times that go back raised to errors (Foxglove
   seeks through the index; the writer logs in time order); no error and no warning may remain;
2. messages: the ``mcap`` reader, protobuf messages parsed by ``mcap-protobuf-support`` (the
   ``protobuf`` package, from the file's own ``FileDescriptorSet``) with no unknown fields left
   over, JSON messages against the subset of JSON Schema the writer declares (a non-finite number
   is written as ``null``);
3. what Foxglove needs beyond the container: ``foxglove.*`` protobuf schemas (the expected one on
   the writer's topics), ``/tf`` stamps equal to log times, unit quaternions in every transform
   and primitive pose, and every ``foxglove.SceneUpdate`` entity's frame reachable from the world
   frame through the transforms logged up to the entity's time.

:func:`read_messages` gives every message as a plain dict (protobuf: the fields that are set);
:func:`decode_as` decodes bytes as one SDK message type.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any, NamedTuple

from google.protobuf.message import DecodeError
from google.protobuf.message import Message as ProtoMessage
from google.protobuf.unknown_fields import UnknownFieldSet
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Schema
from mcap_protobuf.decoder import DecoderFactory
from pymcap_cli.doctor import FindingCode, McapDoctor, Severity

__all__ = [
    "EXPECTED_SCHEMAS",
    "ChannelSummary",
    "McapCheckError",
    "McapReport",
    "check_episode",
    "decode_as",
    "doctor_findings",
    "read_messages",
    "to_dict",
]

_SCENE = "foxglove.SceneUpdate"
EXPECTED_SCHEMAS = {"/tf": "foxglove.FrameTransforms", "/contacts": _SCENE}
EXPECTED_SCHEMAS |= {f"/scene/{name}": _SCENE for name in ("collision", "visual", "goal")}
QUAT_TOL = 1e-6  # |norm - 1| allowed for a unit quaternion
_ENCODINGS = {("protobuf", "protobuf"), ("jsonschema", "json")}
_REQUIRED_STRUCTURE = (  # info by default in the doctor; errors for an episode log
    FindingCode.NO_SUMMARY_SECTION,
    FindingCode.MISSING_STATISTICS,
    FindingCode.MISSING_CHUNK_INDEXES,
    FindingCode.MISSING_MESSAGE_INDEXES,
    FindingCode.MISSING_SUMMARY_OFFSETS,
    FindingCode.NON_MONOTONIC_LOG_TIME,
)
_JSON_TYPES = {"number": (int, float), "integer": (int,), "boolean": (bool,), "string": (str,)}
_JSON_TYPES |= {"object": (dict,), "array": (list,)}


class McapCheckError(AssertionError):
    """A file that fails the episode-log check; the message says what and where."""


class ChannelSummary(NamedTuple):
    """One channel of a checked file."""

    schema_name: str
    schema_encoding: str
    message_encoding: str
    message_count: int


class McapReport(NamedTuple):
    """What :func:`check_episode` found in a file that passed."""

    path: str
    size_bytes: int
    channels: dict[str, ChannelSummary]  # topic -> summary
    metadata: dict[str, dict[str, str]]  # record name -> key/values
    frame_ids: tuple[str, ...]  # every child frame published on foxglove.FrameTransforms
    compression: frozenset[str]  # chunk compressions, e.g. {"zstd"}
    message_count: int
    start_time: float  # [s]
    end_time: float  # [s]


def to_dict(message: ProtoMessage) -> dict[str, Any]:
    """The fields of a protobuf message that are set (proto3: non-default), recursively."""
    out: dict[str, Any] = {}
    for field, value in message.ListFields():
        if field.message_type is not None:
            value = [to_dict(v) for v in value] if field.is_repeated else to_dict(value)
        elif field.is_repeated:
            value = list(value)
        out[field.name] = value
    return out


def _unknown_fields(message: ProtoMessage, where: str) -> str | None:
    """Path of the first (sub)message with fields its schema does not declare, or None."""
    if len(UnknownFieldSet(message)):
        return where
    for field, value in message.ListFields():
        if field.message_type is None:
            continue
        for i, sub in enumerate(value if field.is_repeated else [value]):
            found = _unknown_fields(sub, f"{where}.{field.name}[{i}]")
            if found:
                return found
    return None


def decode_as(message_type: Any, data: bytes) -> dict[str, Any]:
    """Decodes ``data`` with protobuf as the schema of a foxglove SDK message type (e.g.
    ``foxglove.messages.SceneUpdate``), from the ``FileDescriptorSet`` the SDK writes to files.

    Raises:
        McapCheckError: the bytes do not parse or carry undeclared fields.
    """
    sdk = message_type.get_schema()
    schema = Schema(id=1, name=sdk.name, encoding=sdk.encoding, data=bytes(sdk.data))
    decoder = DecoderFactory().decoder_for("protobuf", schema)
    try:
        decoded = decoder(data)
    except DecodeError as err:
        raise McapCheckError(f"bytes do not decode as {sdk.name} ({err})") from err
    unknown = _unknown_fields(decoded, sdk.name)
    if unknown:
        raise McapCheckError(f"{unknown} has fields its schema does not declare")
    return to_dict(decoded)


def doctor_findings(path: Path, *, strict: bool = True) -> list[str]:
    """The doctor's errors and warnings for ``path`` (with the episode-log overrides)."""
    overrides = {code: Severity.ERROR for code in _REQUIRED_STRUCTURE} if strict else None
    doctor = McapDoctor(strict_message_order=strict, severity_overrides=overrides)
    with path.open("rb") as stream:
        report = doctor.examine(stream, path.stat().st_size, str(path))
    return [
        f"{f.severity.value} {f.code.name}: {f.message}"
        for f in report.findings
        if f.severity in (Severity.ERROR, Severity.WARNING)
    ]


def _messages(path: Path) -> Iterator[tuple[Any, Any, Any, Any]]:
    """(schema, channel, message, decoded) in file order; decoded is a protobuf message or the
    parsed JSON value.

    Raises:
        McapCheckError: a message that does not parse (naming its topic, index and time).
    """
    factory = DecoderFactory()
    decoders: dict[int, Any] = {}
    counts: dict[int, int] = {}
    with path.open("rb") as stream:
        for schema, channel, message in make_reader(stream).iter_messages(log_time_order=False):
            index = counts[channel.id] = counts.get(channel.id, -1) + 1
            try:
                if channel.message_encoding == "json":
                    decoded = json.loads(message.data)
                else:
                    if channel.id not in decoders:
                        decoders[channel.id] = factory.decoder_for(channel.message_encoding, schema)
                    decoded = decoders[channel.id](message.data)
            except (DecodeError, ValueError) as err:  # bytes that do not parse
                raise McapCheckError(
                    f"{channel.topic} message {index} (t={message.log_time * 1e-9:.6f} s) does not "
                    f"decode as {schema.name} ({type(err).__name__}: {err})"
                ) from err
            yield schema, channel, message, decoded


def read_messages(path: Path) -> list[tuple[str, int, dict]]:
    """(topic, log time [ns], message as a dict) of every message in file order."""
    return [
        (
            channel.topic,
            message.log_time,
            decoded if isinstance(decoded, dict) else to_dict(decoded),
        )
        for _, channel, message, decoded in _messages(Path(path))
    ]


def _check_json(value: Any, schema: dict[str, Any] | None, where: str) -> None:
    """Checks ``value`` against the subset of JSON Schema the writer declares."""
    kind = (schema or {}).get("type")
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


def _check_unit(quat: dict[str, float], where: str) -> None:
    norm = math.sqrt(sum(quat.get(k, 0.0) ** 2 for k in "xyzw"))
    if not abs(norm - 1.0) <= QUAT_TOL:
        raise McapCheckError(f"{where}: quaternion {quat} has norm {norm:.9g}, not 1")


def _primitive_poses(entity: dict[str, Any]) -> Iterator[tuple[str, dict]]:
    for key, value in entity.items():
        if isinstance(value, list):
            for i, item in enumerate(value):
                if isinstance(item, dict) and "pose" in item:
                    yield f"{key}[{i}]", item["pose"]


def _reachable(frame: str, parents: dict[str, str], world: str) -> bool:
    seen = set()
    while frame != world:
        if frame in seen or frame not in parents:
            return False
        seen.add(frame)
        frame = parents[frame]
    return True


def _check_frames(world: str, tf_events: list, scene_events: list) -> None:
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
            raise McapCheckError(
                f"frame {frame!r} of {topic} entity {entity!r} at t={t_ns * 1e-9:.6f} s is not "
                f"reachable from {world!r} through /tf (frames known then: {known})"
            )


def check_episode(
    path: str | os.PathLike[str],
    *,
    world_frame: str = "world",
    require_topics: Sequence[str] = (),
    require_metadata: Sequence[str] = (),
) -> McapReport:
    """Checks an episode MCAP (see the module docstring) and reports what it holds.

    Args:
        path: the ``.mcap`` file.
        world_frame: the root frame SceneUpdate entities must be reachable from.
        require_topics: topics that must be present with at least one message.
        require_metadata: keys that the ``episode`` metadata record must hold.

    Raises:
        McapCheckError: the first problem found, naming the file (and topic, message, time).
    """
    path = Path(path)
    if not path.is_file():
        raise McapCheckError(f"{path}: no such file")
    findings = doctor_findings(path)
    if findings:
        raise McapCheckError(f"{path}: mcap doctor: " + "; ".join(findings[:5]))
    try:
        return _check_content(path, world_frame, require_topics, require_metadata)
    except McapCheckError as err:
        raise McapCheckError(f"{path}: {err}") from None
    except (McapError, EOFError, OSError, ValueError, KeyError) as err:  # past the doctor
        raise McapCheckError(f"{path}: unreadable MCAP ({type(err).__name__}: {err})") from err


def _check_content(
    path: Path, world: str, require_topics: Sequence[str], require_metadata: Sequence[str]
) -> McapReport:
    with path.open("rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        metadata = {record.name: dict(record.metadata) for record in reader.iter_metadata()}
    if summary is None or summary.statistics is None or not summary.chunk_indexes:
        raise McapCheckError("no summary with statistics and chunk indexes")
    json_schemas: dict[int, dict] = {}
    for channel in summary.channels.values():
        schema = summary.schemas.get(channel.schema_id)
        if schema is None:
            raise McapCheckError(f"channel {channel.topic} has no schema")
        pair = (schema.encoding, channel.message_encoding)
        if pair not in _ENCODINGS:
            raise McapCheckError(f"channel {channel.topic}: encoding {pair} not in {_ENCODINGS}")
        expected = EXPECTED_SCHEMAS.get(channel.topic)
        if schema.encoding == "protobuf" and not schema.name.startswith("foxglove."):
            raise McapCheckError(f"channel {channel.topic}: schema {schema.name} is not foxglove.*")
        if expected is not None and schema.name != expected:
            raise McapCheckError(f"channel {channel.topic}: schema {schema.name}, not {expected}")
        if schema.encoding == "jsonschema":
            json_schemas[channel.id] = json.loads(schema.data) if schema.data else {}
            if json_schemas[channel.id].get("type") != "object":
                raise McapCheckError(f"channel {channel.topic}: jsonschema is not an object schema")

    counts = dict.fromkeys(summary.channels, 0)
    tf_events: list[tuple[int, list[tuple[str, str]]]] = []
    scene_events: list[tuple[int, str, str, str]] = []
    frame_ids: set[str] = set()
    for schema, channel, message, decoded in _messages(path):
        t = message.log_time
        where = f"{channel.topic} message {counts[channel.id]} (t={t * 1e-9:.6f} s)"
        counts[channel.id] += 1
        if channel.id in json_schemas:
            _check_json(decoded, json_schemas[channel.id], where)
            continue
        unknown = _unknown_fields(decoded, schema.name)
        if unknown:
            raise McapCheckError(f"{where}: {unknown} has fields its schema does not declare")
        value = to_dict(decoded)
        if schema.name == "foxglove.FrameTransforms":
            pairs = []
            for i, tf in enumerate(value.get("transforms", [])):
                stamp = tf.get("timestamp", {})
                if stamp.get("seconds", 0) * 1_000_000_000 + stamp.get("nanos", 0) != t:
                    raise McapCheckError(f"{where}: transform {i} stamp differs from the log time")
                _check_unit(tf.get("rotation", {}), f"{where}: transform {i} rotation")
                pairs.append((tf.get("parent_frame_id", ""), tf.get("child_frame_id", "")))
                frame_ids.add(pairs[-1][1])
            tf_events.append((t, pairs))
        elif schema.name == "foxglove.SceneUpdate":
            for entity in value.get("entities", []):
                eid = entity.get("id", "")
                for prim, pose in _primitive_poses(entity):
                    _check_unit(pose.get("orientation", {}), f"{where}: entity {eid!r} {prim}")
                scene_events.append((t, channel.topic, eid, entity.get("frame_id", "")))
    for cid, count in counts.items():
        expected = summary.statistics.channel_message_counts.get(cid, 0)
        if count != expected:
            topic = summary.channels[cid].topic
            raise McapCheckError(f"{topic}: read {count} messages, statistics say {expected}")
    _check_frames(world, tf_events, scene_events)

    by_topic = {
        channel.topic: ChannelSummary(
            summary.schemas[channel.schema_id].name,
            summary.schemas[channel.schema_id].encoding,
            channel.message_encoding,
            counts[cid],
        )
        for cid, channel in summary.channels.items()
    }
    for topic in require_topics:
        if by_topic.get(topic, ChannelSummary("", "", "", 0)).message_count == 0:
            raise McapCheckError(
                f"required topic {topic} is missing or empty; has {sorted(by_topic)}"
            )
    missing = [key for key in require_metadata if key not in metadata.get("episode", {})]
    if missing:
        raise McapCheckError(
            f"episode metadata lacks {missing}; has {sorted(metadata.get('episode', {}))}"
        )
    stats = summary.statistics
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
