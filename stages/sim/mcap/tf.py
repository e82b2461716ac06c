"""The writer's hot-path encoder for ``/tf`` messages (``foxglove.FrameTransforms``).

A frame of a hand episode publishes 20-30 transforms; building SDK message objects per body and
frame costs more than simulating it, so :class:`FrameTransformsEncoder` writes the protobuf wire
format from a byte template with two numpy scatters. The schema stays the SDK's
(``FrameTransforms.get_schema()``); the tests check the bytes against the SDK's encoding and
decode every file with the ``protobuf`` package.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["FrameTransformsEncoder"]


def _varint(value: int) -> bytes:
    out = bytearray()
    while True:
        byte, value = value & 0x7F, value >> 7
        if value:
            out.append(byte | 0x80)
        else:
            out.append(byte)
            return bytes(out)


def _length_delimited(number: int, payload: bytes) -> bytes:
    """A length-delimited field (string, bytes or sub-message) with field number ``number``."""
    return bytes([number << 3 | 2]) + _varint(len(payload)) + payload


def _timestamp(number: int, t_ns: int) -> bytes:
    """A ``google.protobuf.Timestamp`` field for ``t_ns`` [ns] (zero parts omitted)."""
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    body = (b"\x08" + _varint(sec) if sec else b"") + (b"\x10" + _varint(nsec) if nsec else b"")
    return _length_delimited(number, body)


def _doubles(number: int, count: int) -> bytes:
    """A sub-message of ``count`` zeroed ``double`` fields numbered 1..count."""
    body = b"".join(bytes([(i + 1) << 3 | 1]) + bytes(8) for i in range(count))
    return _length_delimited(number, body)


# foxglove.FrameTransform fields 4 (translation: Vector3 x, y, z) and 5 (rotation: Quaternion
# x, y, z, w), every double written; the value of double k starts 1 tag byte after its field.
_TF_POSE = _doubles(4, 3) + _doubles(5, 4)
_TF_DOUBLES = [2 + 1 + 9 * k for k in range(3)] + [2 + 27 + 2 + 1 + 9 * k for k in range(4)]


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
            _length_delimited(2, parent.encode()) + _length_delimited(3, c.encode())
            for c in self.children
        ]
        self._templates: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def _template(self, stamp_len: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        blob, stamp_at, double_at = bytearray(), [], []
        for head in self._heads:
            blob += b"\x0a" + _varint(stamp_len + len(head) + len(_TF_POSE))
            stamp_at.append(len(blob))
            blob += bytes(stamp_len) + head
            double_at += [len(blob) + offset for offset in _TF_DOUBLES]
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
        stamp = _timestamp(1, t_ns)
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
