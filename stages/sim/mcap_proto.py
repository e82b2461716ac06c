"""Protobuf decoding driven by the ``FileDescriptorSet`` an MCAP schema carries.

MCAP files with protobuf channels embed their message definitions as a serialized
``google.protobuf.FileDescriptorSet``. This module reads that set and decodes messages into plain
dicts with the protobuf wire format, so :mod:`stages.sim.mcap_check` can verify every message
without the ``protobuf`` package. Decoding is strict: unknown field numbers, wire types that do not
match the declared type, truncated data and invalid UTF-8 all raise :class:`ProtoDecodeError`.
It also holds the writer's hot-path encoder for ``/tf``, :class:`FrameTransformsEncoder`.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

__all__ = [
    "FrameTransformsEncoder",
    "MessageTypes",
    "ProtoDecodeError",
    "decode_message",
    "double_field",
    "length_delimited",
    "message_field",
    "parse_descriptor_set",
    "quaternion_field",
    "timestamp_field",
    "vector3_field",
]

# FieldDescriptorProto.Type values.
_DOUBLE, _FLOAT, _INT64, _UINT64, _INT32, _FIXED64, _FIXED32, _BOOL = 1, 2, 3, 4, 5, 6, 7, 8
_STRING, _GROUP, _MESSAGE, _BYTES, _UINT32, _ENUM = 9, 10, 11, 12, 13, 14
_SFIXED32, _SFIXED64, _SINT32, _SINT64 = 15, 16, 17, 18
_VARINT_TYPES = {_INT64, _UINT64, _INT32, _BOOL, _UINT32, _ENUM, _SINT32, _SINT64}
_WIRE = {t: 0 for t in _VARINT_TYPES} | {_DOUBLE: 1, _FIXED64: 1, _SFIXED64: 1}
_WIRE |= {_FLOAT: 5, _FIXED32: 5, _SFIXED32: 5, _STRING: 2, _BYTES: 2, _MESSAGE: 2}
_FIXED_FMT = {_DOUBLE: "<d", _FIXED64: "<Q", _SFIXED64: "<q", _FLOAT: "<f", _FIXED32: "<I"}
_FIXED_FMT[_SFIXED32] = "<i"
_LABEL_REPEATED = 3


class ProtoDecodeError(ValueError):
    """Bytes that do not decode as the declared protobuf message."""


class Field(NamedTuple):
    """One declared field of a message type."""

    name: str
    type: int  # FieldDescriptorProto.Type
    repeated: bool
    type_name: str  # fully qualified message/enum name without the leading dot, or ""


MessageTypes = dict[str, dict[int, Field]]  # full message name -> field number -> Field


def _varint(buf: bytes, pos: int) -> tuple[int, int]:
    result = shift = 0
    while True:
        if pos >= len(buf):
            raise ProtoDecodeError("truncated varint")
        byte = buf[pos]
        pos += 1
        result |= (byte & 0x7F) << shift
        if not byte & 0x80:
            return result, pos
        shift += 7
        if shift > 63:
            raise ProtoDecodeError("varint longer than 10 bytes")


def _fields(buf: bytes) -> list[tuple[int, int, Any]]:
    """Raw (field number, wire type, value) triples; value is int or bytes."""
    out, pos, end = [], 0, len(buf)
    while pos < end:
        key, pos = _varint(buf, pos)
        number, wire = key >> 3, key & 7
        if number == 0:
            raise ProtoDecodeError("field number 0")
        if wire == 0:
            value, pos = _varint(buf, pos)
        elif wire == 1 or wire == 5:
            size = 8 if wire == 1 else 4
            if pos + size > end:
                raise ProtoDecodeError("truncated fixed-width field")
            value, pos = buf[pos : pos + size], pos + size
        elif wire == 2:
            size, pos = _varint(buf, pos)
            if pos + size > end:
                raise ProtoDecodeError(f"field {number}: length {size} runs past the message end")
            value, pos = buf[pos : pos + size], pos + size
        else:
            raise ProtoDecodeError(f"field {number}: unsupported wire type {wire}")
        out.append((number, wire, value))
    return out


def _strings(raw: list[tuple[int, int, Any]], number: int) -> list[str]:
    return [bytes(v).decode() for n, w, v in raw if n == number and w == 2]


def _collect(raw_message: bytes, prefix: str, types: MessageTypes) -> None:
    raw = _fields(raw_message)
    name = prefix + _strings(raw, 1)[0]
    fields: dict[int, Field] = {}
    for n, w, value in raw:
        if n == 2 and w == 2:  # FieldDescriptorProto
            f = {fn: fv for fn, _, fv in _fields(value)}
            type_name = bytes(f.get(6, b"")).decode().lstrip(".")
            fields[f[3]] = Field(bytes(f[1]).decode(), f[5], f.get(4) == _LABEL_REPEATED, type_name)
        elif n == 3 and w == 2:  # nested DescriptorProto
            _collect(value, name + ".", types)
    types[name] = fields


def parse_descriptor_set(data: bytes) -> MessageTypes:
    """Message types declared in a serialized ``FileDescriptorSet``.

    Args:
        data: the MCAP schema's ``data`` of a ``protobuf`` schema.

    Returns:
        Full message name (e.g. "foxglove.FrameTransforms") -> field number -> Field.
    """
    types: MessageTypes = {}
    for n, w, file_bytes in _fields(data):
        if n != 1 or w != 2:
            continue
        raw = _fields(file_bytes)
        package = (_strings(raw, 2) or [""])[0]
        prefix = f"{package}." if package else ""
        for fn, fw, message in raw:
            if fn == 4 and fw == 2:
                _collect(message, prefix, types)
    return types


def _scalar(kind: int, value: Any) -> Any:
    if kind in _FIXED_FMT:
        return struct.unpack(_FIXED_FMT[kind], value)[0]
    if kind == _BOOL:
        return bool(value)
    if kind in (_INT64, _INT32, _ENUM):
        return value - (1 << 64) if value >= 1 << 63 else value
    if kind in (_SINT32, _SINT64):
        return (value >> 1) ^ -(value & 1)
    return value


def _packed(kind: int, data: bytes) -> list[Any]:
    if kind in _FIXED_FMT:
        size = struct.calcsize(_FIXED_FMT[kind])
        if len(data) % size:
            raise ProtoDecodeError("packed fixed-width field with a partial element")
        return [struct.unpack_from(_FIXED_FMT[kind], data, i)[0] for i in range(0, len(data), size)]
    out, pos = [], 0
    while pos < len(data):
        value, pos = _varint(data, pos)
        out.append(_scalar(kind, value))
    return out


def decode_message(types: MessageTypes, name: str, data: bytes) -> dict[str, Any]:
    """Decodes ``data`` as message ``name``; absent fields are absent from the dict.

    Raises:
        ProtoDecodeError: the bytes do not match the declared message.
    """
    if name not in types:
        raise ProtoDecodeError(f"message type {name!r} is not in the schema")
    declared = types[name]
    out: dict[str, Any] = {}
    for number, wire, value in _fields(data):
        field = declared.get(number)
        if field is None:
            raise ProtoDecodeError(f"{name}: unknown field number {number}")
        kind = field.type
        if kind == _GROUP:
            raise ProtoDecodeError(f"{name}.{field.name}: groups are not supported")
        if wire == 2 and field.repeated and _WIRE[kind] != 2:
            out.setdefault(field.name, []).extend(_packed(kind, value))
            continue
        if wire != _WIRE[kind]:
            raise ProtoDecodeError(
                f"{name}.{field.name}: wire type {wire} does not match declared type {kind}"
            )
        if kind == _MESSAGE:
            item: Any = decode_message(types, field.type_name, value)
        elif kind == _STRING:
            try:
                item = bytes(value).decode("utf-8")
            except UnicodeDecodeError as err:
                raise ProtoDecodeError(f"{name}.{field.name}: invalid UTF-8") from err
        elif kind == _BYTES:
            item = bytes(value)
        else:
            item = _scalar(kind, value)
        if field.repeated:
            out.setdefault(field.name, []).append(item)
        else:
            out[field.name] = item
    return out


def _varint_bytes(value: int) -> bytes:
    out = bytearray()
    while True:
        byte, value = value & 0x7F, value >> 7
        if value:
            out.append(byte | 0x80)
        else:
            out.append(byte)
            return bytes(out)


def length_delimited(number: int, payload: bytes) -> bytes:
    """A length-delimited field (string, bytes or sub-message) with field number ``number``."""
    return bytes([number << 3 | 2]) + _varint_bytes(len(payload)) + payload


def double_field(number: int, name: str) -> list:
    """Layout of a ``double`` field whose value comes from column ``name``."""
    return [number << 3 | 1, name]


def message_field(number: int, *fields: list) -> list:
    """Layout of a length-delimited sub-message made of fixed-size fields."""
    body = [item for field in fields for item in field]
    size = sum(8 if isinstance(item, str) else 1 for item in body)
    return [number << 3 | 2, *_varint_bytes(size), *body]


def vector3_field(number: int, prefix: str) -> list:
    """A ``foxglove.Vector3`` from columns ``<prefix>x``, ``<prefix>y``, ``<prefix>z``."""
    return message_field(number, *(double_field(i + 1, prefix + c) for i, c in enumerate("xyz")))


def quaternion_field(number: int, prefix: str) -> list:
    """A ``foxglove.Quaternion`` from columns ``<prefix>qx`` ... ``<prefix>qw``."""
    return message_field(
        number, *(double_field(i + 1, f"{prefix}q{c}") for i, c in enumerate("xyzw"))
    )


def timestamp_field(number: int, t_ns: int) -> bytes:
    """A ``google.protobuf.Timestamp`` field for ``t_ns`` [ns]."""
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    body = (b"\x08" + _varint_bytes(sec) if sec else b"") + (
        b"\x10" + _varint_bytes(nsec) if nsec else b""
    )
    return length_delimited(number, body)


def _flatten(layout: Sequence[int | str]) -> tuple[bytes, dict[str, int]]:
    """Bytes of a layout with zeroed doubles, and the byte offset of each named double."""
    out, offsets = bytearray(), {}
    for item in layout:
        if isinstance(item, str):
            offsets[item] = len(out)
            out += bytes(8)
        else:
            out.append(item)
    return bytes(out), offsets


# foxglove.FrameTransform fields 4 (translation) and 5 (rotation), every double written.
_TF_POSE, _TF_OFFSETS = _flatten(vector3_field(4, "") + quaternion_field(5, ""))
_TF_COLUMNS = ("x", "y", "z", "qx", "qy", "qz", "qw")


class FrameTransformsEncoder:
    """Encodes ``foxglove.FrameTransforms`` for a fixed list of child frames, vectorized.

    The message is a byte template per timestamp length (names, tags and lengths are constant);
    a frame fills in its stamp and poses with two numpy scatters, instead of building SDK objects
    per body. The output is byte-identical to the SDK's encoding when no value is zero (the SDK
    omits zero fields; this encoder writes them, which decoders accept), see the tests.

    Args:
        parent: parent frame id of every transform.
        children: child frame ids, in the row order of the poses passed to :meth:`encode`.
    """

    def __init__(self, parent: str, children: Sequence[str]) -> None:
        self.children = tuple(children)
        self._heads = [
            length_delimited(2, parent.encode()) + length_delimited(3, c.encode())
            for c in self.children
        ]
        self._templates: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def _template(self, stamp_len: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        blob, stamp_at, double_at = bytearray(), [], []
        for head in self._heads:
            blob += b"\x0a" + _varint_bytes(stamp_len + len(head) + len(_TF_POSE))
            stamp_at.append(len(blob))
            blob += bytes(stamp_len) + head
            double_at += [len(blob) + _TF_OFFSETS[c] for c in _TF_COLUMNS]
            blob += _TF_POSE
        eight = np.arange(8)
        stamp_idx = (np.array(stamp_at)[:, None] + np.arange(stamp_len)).ravel()
        double_idx = (np.array(double_at)[:, None] + eight).ravel()
        return np.frombuffer(bytes(blob), np.uint8), stamp_idx, double_idx

    def encode(self, t_ns: int, pos: np.ndarray, quat_wxyz: np.ndarray) -> bytes:
        """Serialized message with every transform stamped ``t_ns`` [ns].

        Args:
            t_ns: timestamp [ns].
            pos: translations [m].  # (N, 3)
            quat_wxyz: rotations as MuJoCo quaternions (w, x, y, z).  # (N, 4)
        """
        stamp = timestamp_field(1, t_ns)
        if len(stamp) not in self._templates:
            self._templates[len(stamp)] = self._template(len(stamp))
        template, stamp_idx, double_idx = self._templates[len(stamp)]
        values = np.empty((len(self.children), 7))
        values[:, :3] = pos
        values[:, 3:6] = quat_wxyz[:, 1:]
        values[:, 6] = quat_wxyz[:, 0]
        buf = template.copy()
        buf[stamp_idx] = np.tile(np.frombuffer(stamp, np.uint8), len(self.children))
        buf[double_idx] = values.astype("<f8").view(np.uint8).ravel()
        return buf.tobytes()
