"""Tests of stages.sim.mcap_proto against messages encoded by the foxglove SDK."""

from __future__ import annotations

import numpy as np
import pytest
from foxglove.messages import (
    Color,
    Duration,
    FrameTransform,
    FrameTransforms,
    KeyValuePair,
    LinePrimitive,
    LinePrimitiveLineType,
    Point3,
    Quaternion,
    SceneEntity,
    SceneEntityDeletion,
    SceneEntityDeletionType,
    SceneUpdate,
    Timestamp,
    TriangleListPrimitive,
    Vector3,
)

from stages.sim.mcap_proto import (
    FrameTransformsEncoder,
    ProtoDecodeError,
    decode_message,
    parse_descriptor_set,
)

TYPES = parse_descriptor_set(SceneUpdate.get_schema().data)


def test_descriptor_set_lists_foxglove_and_well_known_types():
    assert {"foxglove.SceneUpdate", "foxglove.SceneEntity", "google.protobuf.Timestamp"} <= set(
        TYPES
    )
    fields = {f.name: f for f in TYPES["foxglove.TriangleListPrimitive"].values()}
    assert fields["indices"].repeated and fields["points"].type_name == "foxglove.Point3"


def test_round_trip_of_every_field_kind():
    entity = SceneEntity(
        timestamp=Timestamp(sec=12, nsec=345),
        frame_id="pälm",  # non-ASCII string
        id="e1",
        lifetime=Duration(sec=-3, nsec=7),  # negative int32 -> 10-byte varint
        frame_locked=True,
        metadata=[KeyValuePair(key="k", value="v")],
        triangles=[
            TriangleListPrimitive(
                points=[Point3(x=-1.5, y=0.25, z=1e-9), Point3(x=2.0)],
                color=Color(r=0.5, a=1.0),
                indices=[0, 1, 70000],  # packed repeated uint32
            )
        ],
        lines=[LinePrimitive(type=LinePrimitiveLineType.LineLoop, thickness=0.01)],
    )
    deletion = SceneEntityDeletion(type=SceneEntityDeletionType.All, id="old")
    update = SceneUpdate(entities=[entity], deletions=[deletion])
    decoded = decode_message(TYPES, "foxglove.SceneUpdate", update.encode())
    (e,) = decoded["entities"]
    assert e["timestamp"] == {"seconds": 12, "nanos": 345}
    assert e["frame_id"] == "pälm" and e["id"] == "e1" and e["frame_locked"] is True
    assert e["lifetime"] == {"seconds": -3, "nanos": 7}
    assert e["metadata"] == [{"key": "k", "value": "v"}]
    (tri,) = e["triangles"]
    assert tri["points"] == [{"x": -1.5, "y": 0.25, "z": 1e-9}, {"x": 2.0}]
    assert tri["indices"] == [0, 1, 70000]
    assert tri["color"]["r"] == pytest.approx(0.5)
    assert e["lines"][0]["type"] == int(LinePrimitiveLineType.LineLoop.value)
    assert decoded["deletions"] == [{"type": int(SceneEntityDeletionType.All.value), "id": "old"}]


@pytest.mark.parametrize(
    ("data", "match"),
    [
        # Field 1 of SceneUpdate is `deletions` (SceneEntityDeletion: 2 type, 3 id).
        (b"\x0a\x05\x12", "runs past"),  # length 5, 1 byte present
        (b"\x38\x01", "unknown field number 7"),
        (b"\x0d\x00\x00\x00\x00", "wire type 5 does not match"),  # deletions as fixed32
        (b"\x0a\x02\x1a\x80", "truncated varint"),  # inner id length varint cut
        (b"\x0a\x03\x12\x01\x00", "type: wire type 2 does not match"),  # enum as bytes
        (b"\x0a\x03\x1a\x01\xff", "invalid UTF-8"),
    ],
)
def test_malformed_bytes_raise(data, match):
    with pytest.raises(ProtoDecodeError, match=match):
        decode_message(TYPES, "foxglove.SceneUpdate", data)


def test_unknown_message_type_raises():
    with pytest.raises(ProtoDecodeError, match="not in the schema"):
        decode_message(TYPES, "foxglove.Nope", b"")


def _sdk_transforms(t_ns: int, names: list[str], pos: np.ndarray, quat: np.ndarray) -> bytes:
    stamp = Timestamp(sec=t_ns // 10**9, nsec=t_ns % 10**9)
    return FrameTransforms(
        transforms=[
            FrameTransform(
                timestamp=stamp,
                parent_frame_id="world",
                child_frame_id=name,
                translation=Vector3(x=p[0], y=p[1], z=p[2]),
                rotation=Quaternion(x=q[1], y=q[2], z=q[3], w=q[0]),
            )
            for name, p, q in zip(names, pos.tolist(), quat.tolist(), strict=True)
        ]
    ).encode()


@pytest.mark.parametrize("t_ns", [0, 20_000_000, 1_500_000_000, 4_000_000_000_000])
def test_frame_transforms_encoder_matches_the_sdk(t_ns):
    rng = np.random.default_rng(t_ns % 97)
    names = ["palm", "ff/distal", "body_7", "a" * 150]  # a name longer than a 1-byte varint
    pos, quat = rng.normal(size=(4, 3)), rng.normal(size=(4, 4))
    encoder = FrameTransformsEncoder("world", names)
    ours = encoder.encode(t_ns, pos, quat)
    assert ours == _sdk_transforms(t_ns, names, pos, quat)  # byte for byte
    # With zeros the SDK omits fields and we write them explicitly: same decoded message.
    pos[1], quat[2] = 0.0, (1.0, 0.0, 0.0, 0.0)
    types = parse_descriptor_set(FrameTransforms.get_schema().data)
    ours = decode_message(types, "foxglove.FrameTransforms", encoder.encode(t_ns, pos, quat))
    sdk = decode_message(types, "foxglove.FrameTransforms", _sdk_transforms(t_ns, names, pos, quat))
    for a, b in zip(ours["transforms"], sdk["transforms"], strict=True):
        for key in ("translation", "rotation"):
            assert {k: v for k, v in a[key].items() if v != 0.0} == b.get(key, {})
