"""Tests of stages.sim.mcap.tf: the vectorized /tf encoder against the foxglove SDK's encoding."""

from __future__ import annotations

import numpy as np
import pytest
from foxglove.messages import FrameTransform, FrameTransforms, Quaternion, Timestamp, Vector3

from stages.sim.mcap.tf import FrameTransformsEncoder
from tests.stages.sim.mcap.checks import decode_as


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
    decoded = decode_as(FrameTransforms, ours)["transforms"]  # protobuf reads it back
    assert [tf["child_frame_id"] for tf in decoded] == names
    assert [tf["rotation"]["w"] for tf in decoded] == quat[:, 0].tolist()
    # With zeros the SDK omits fields and we write them explicitly: same decoded message.
    pos[1], quat[2] = 0.0, (1.0, 0.0, 0.0, 0.0)
    ours = decode_as(FrameTransforms, encoder.encode(t_ns, pos, quat))
    assert ours == decode_as(FrameTransforms, _sdk_transforms(t_ns, names, pos, quat))
    assert ours["transforms"][2]["rotation"] == {"w": 1.0}


def test_frames_in_row_order_and_stamps_of_every_length():
    encoder = FrameTransformsEncoder("world", ["a", "b"])
    pos = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    quat = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])
    for t_ns in (1, 999_999_999, 2**40):  # 1- to 6-byte varints: one template each
        (a, b) = decode_as(FrameTransforms, encoder.encode(t_ns, pos, quat))["transforms"]
        stamp = {"seconds": t_ns // 10**9, "nanos": t_ns % 10**9}
        assert a["timestamp"] == {k: v for k, v in stamp.items() if v}
        assert (a["child_frame_id"], b["child_frame_id"]) == ("a", "b")
        assert b["translation"] == {"x": 4.0, "y": 5.0, "z": 6.0} and b["rotation"] == {"x": 1.0}
