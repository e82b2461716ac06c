"""Tests of the read-back checks (tests/stages/sim/mcap/checks.py): they pass the writer's files
and catch deliberately broken ones (structure, bytes, frame tree, quaternions, schemas, JSON)."""

from __future__ import annotations

from pathlib import Path

import foxglove
import mujoco
import pytest
from foxglove.channels import FrameTransformsChannel, SceneUpdateChannel
from foxglove.messages import (
    CubePrimitive,
    FrameTransform,
    FrameTransforms,
    Pose,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    Timestamp,
)
from mcap.exceptions import McapError
from mcap.writer import IndexType
from mcap.writer import Writer as RawWriter

from stages.sim.mcap.contacts import contacts_from_data
from stages.sim.mcap.writer import EpisodeWriter
from tests.stages.sim.mcap.checks import McapCheckError, check_episode, decode_as, read_messages

XML = """
<mujoco>
  <worldbody>
    <geom type="plane" size="1 1 .1"/>
    <body name="finger" pos="0 0 .2">
      <joint type="slide" axis="0 0 1"/>
      <geom type="capsule" size=".01 .03"/>
    </body>
    <body name="object" pos="0 0 .05"><freejoint/><geom type="box" size=".02 .02 .02"/></body>
  </worldbody>
</mujoco>
"""
MS = 1_000_000  # [ns]
IDENTITY = Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)


def write_episode(path: Path, frames: int = 20) -> Path:
    model = mujoco.MjModel.from_xml_string(XML)
    data = mujoco.MjData(model)
    with EpisodeWriter(path, model, metadata={"seed": "1", "object": "box"}) as w:
        for _ in range(frames):
            for _ in range(4):
                mujoco.mj_step(model, data)
            contacts = contacts_from_data(model, data)
            w.write_frame(data.time, data, contacts=contacts, numeric={"/f": {"x": data.time}})
    return path


def tf(parent: str, child: str, t_ns: int, rotation: Quaternion = IDENTITY) -> FrameTransforms:
    stamp = Timestamp(sec=t_ns // 10**9, nsec=t_ns % 10**9)
    transform = FrameTransform(
        timestamp=stamp, parent_frame_id=parent, child_frame_id=child, rotation=rotation
    )
    return FrameTransforms(transforms=[transform])


def entity_on(frame: str) -> SceneUpdate:
    return SceneUpdate(entities=[SceneEntity(frame_id=frame, id=f"e:{frame}", frame_locked=True)])


class Crafted:
    """A hand-made MCAP file in its own foxglove Context."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.context = foxglove.Context()
        self.writer = foxglove.open_mcap(path, context=self.context)
        self.tf = FrameTransformsChannel("/tf", context=self.context)
        self.scene = SceneUpdateChannel("/scene", context=self.context)

    def __enter__(self) -> Crafted:
        return self

    def __exit__(self, *exc: object) -> None:
        self.writer.close()


def test_writer_output_passes(tmp_path):
    report = check_episode(write_episode(tmp_path / "ok.mcap"), require_topics=["/tf", "/f"])
    assert report.channels["/tf"].message_count == 20
    assert report.channels["/f"].message_count == 20
    assert report.frame_ids == ("finger", "object")
    assert report.metadata["episode"] == {"seed": "1", "object": "box"}
    assert (
        report.message_count == 3 * 20 + 3 + 1
    )  # frames, static scenes, metadata table (unchanged at the end)
    assert report.size_bytes == (tmp_path / "ok.mcap").stat().st_size


def test_missing_truncated_and_foreign_files_fail(tmp_path):
    with pytest.raises(McapCheckError, match="no such file"):
        check_episode(tmp_path / "absent.mcap")
    good = write_episode(tmp_path / "ok.mcap")
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    with pytest.raises(McapCheckError, match="cut.mcap: mcap doctor: error"):
        check_episode(cut)
    with pytest.raises(McapError):
        read_messages(cut)  # the reader alone also refuses it
    text = tmp_path / "text.mcap"
    text.write_text("not an mcap file")
    with pytest.raises(McapCheckError, match="mcap doctor: error"):
        check_episode(text)


def test_requirements_name_what_is_missing(tmp_path):
    path = write_episode(tmp_path / "ok.mcap", frames=3)
    with pytest.raises(McapCheckError, match="/fingers/force"):
        check_episode(path, require_topics=["/fingers/force"])
    with pytest.raises(McapCheckError, match="outcome"):
        check_episode(path, require_metadata=["seed", "outcome"])


def test_entity_on_unpublished_frame_fails(tmp_path):
    with Crafted(tmp_path / "ghost.mcap") as f:
        f.tf.log(tf("world", "hand", 0), log_time=0)
        f.scene.log(entity_on("ghost"), log_time=0)
    with pytest.raises(McapCheckError, match="'ghost'.*not reachable"):
        check_episode(f.path)


def test_frame_must_exist_at_the_entity_time(tmp_path):
    with Crafted(tmp_path / "late.mcap") as f:
        f.scene.log(entity_on("hand"), log_time=5 * MS)
        f.tf.log(tf("world", "hand", 10 * MS), log_time=10 * MS)
    with pytest.raises(McapCheckError, match=r"t=0\.005000"):
        check_episode(f.path)
    with Crafted(tmp_path / "same_time.mcap") as f:  # same time, any order: fine
        f.scene.log(entity_on("hand"), log_time=5 * MS)
        f.tf.log(tf("world", "hand", 5 * MS), log_time=5 * MS)
    check_episode(f.path)


def test_chains_resolve_and_cycles_do_not_hang(tmp_path):
    with Crafted(tmp_path / "chain.mcap") as f:
        f.tf.log(tf("world", "palm", 0), log_time=0)
        f.tf.log(tf("palm", "tip", 0), log_time=0)
        f.scene.log(entity_on("tip"), log_time=MS)
    assert check_episode(f.path).frame_ids == ("palm", "tip")
    with Crafted(tmp_path / "cycle.mcap") as f:
        f.tf.log(tf("b", "a", 0), log_time=0)
        f.tf.log(tf("a", "b", 0), log_time=0)
        f.scene.log(entity_on("a"), log_time=MS)
    with pytest.raises(McapCheckError, match="'a'"):
        check_episode(f.path)


def test_time_going_back_on_a_channel_fails(tmp_path):
    with Crafted(tmp_path / "back.mcap") as f:
        f.tf.log(tf("world", "hand", 10 * MS), log_time=10 * MS)
        f.tf.log(tf("world", "hand", 5 * MS), log_time=5 * MS)
    with pytest.raises(McapCheckError, match="NON_MONOTONIC_LOG_TIME"):
        check_episode(f.path)


def test_tf_stamp_must_equal_log_time(tmp_path):
    with Crafted(tmp_path / "stamp.mcap") as f:
        f.tf.log(tf("world", "hand", 3 * MS), log_time=4 * MS)
    with pytest.raises(McapCheckError, match="/tf message 0.*transform 0 stamp differs"):
        check_episode(f.path)


def test_undecodable_protobuf_fails(tmp_path):
    with Crafted(tmp_path / "garbage.mcap") as f:
        raw = foxglove.Channel(
            "/raw_tf",
            schema=FrameTransforms.get_schema(),
            message_encoding="protobuf",
            context=f.context,
        )
        raw.log(b"\x0a\xff\x01\x02", log_time=0)  # field 1 claims 255 bytes, has 2
    with pytest.raises(
        McapCheckError, match="/raw_tf message 0.*does not decode as foxglove.FrameTransforms"
    ):
        check_episode(f.path)


@pytest.mark.parametrize(
    ("payload", "match"),
    [
        (b'{"x": "fast"}', "expected number"),
        (b'{"x": 1, "y": 2}', "extra"),
        (b"{x", "does not decode.*JSONDecodeError"),
    ],
)
def test_json_against_its_schema(tmp_path, payload, match):
    with Crafted(tmp_path / "json.mcap") as f:
        schema = {"type": "object", "properties": {"x": {"type": "number"}}, "required": ["x"]}
        channel = foxglove.Channel("/plot", schema=schema, context=f.context)
        channel.log(b'{"x": 1.5}', log_time=0)
        channel.log(payload, log_time=MS)
    with pytest.raises(McapCheckError, match=f"/plot message 1.*{match}"):
        check_episode(f.path)


def test_unknown_encoding_fails(tmp_path):
    with Crafted(tmp_path / "ros.mcap") as f:
        schema = foxglove.Schema(name="std_msgs/String", encoding="ros2msg", data=b"string data")
        channel = foxglove.Channel(
            "/chatter", schema=schema, message_encoding="cdr", context=f.context
        )
        channel.log(b"\x00" * 8, log_time=0)
    with pytest.raises(McapCheckError, match="channel /chatter: encoding"):
        check_episode(f.path)


def test_missing_summary_and_index_fail_in_the_doctor(tmp_path):
    path = tmp_path / "flat.mcap"
    with path.open("wb") as stream:  # valid MCAP, but Foxglove could not seek in it
        raw = RawWriter(stream, index_types=IndexType.NONE, use_statistics=False)
        raw.start()
        schema = raw.register_schema("s", "jsonschema", b'{"type": "object"}')
        channel = raw.register_channel("/n", "json", schema)
        raw.add_message(channel, log_time=0, data=b"{}", publish_time=0)
        raw.finish()
    with pytest.raises(McapCheckError, match="MISSING_STATISTICS"):
        check_episode(path)


@pytest.mark.parametrize(
    ("rotation", "where"),
    [(Quaternion(x=0.0, y=0.0, z=0.0, w=0.0), "norm 0,"), (Quaternion(w=0.9), "norm 0.9,")],
)
def test_non_unit_quaternions_fail(tmp_path, rotation, where):
    with Crafted(tmp_path / "tf.mcap") as f:
        f.tf.log(tf("world", "hand", 0, rotation), log_time=0)
    with pytest.raises(McapCheckError, match=f"/tf message 0.*transform 0 rotation.*{where}"):
        check_episode(f.path)
    with Crafted(tmp_path / "cube.mcap") as f:
        f.tf.log(tf("world", "hand", 0), log_time=0)
        cube = CubePrimitive(pose=Pose(orientation=rotation))
        update = SceneUpdate(entities=[SceneEntity(frame_id="hand", id="box", cubes=[cube])])
        f.scene.log(update, log_time=0)
    with pytest.raises(McapCheckError, match=f"/scene message 0.*'box' cubes\\[0\\].*{where}"):
        check_episode(f.path)


def test_schemas_must_be_the_foxglove_ones(tmp_path):
    with Crafted(tmp_path / "swapped.mcap") as f:
        wrong = SceneUpdateChannel("/tf", context=f.context)  # a SceneUpdate on /tf
        wrong.log(SceneUpdate(), log_time=0)
    with pytest.raises(McapCheckError, match="/tf: schema foxglove.SceneUpdate, not foxglove.Fra"):
        check_episode(f.path)
    with Crafted(tmp_path / "mine.mcap") as f:
        own = foxglove.Schema(name="acme.Pose", encoding="protobuf", data=b"")
        foxglove.Channel("/pose", schema=own, message_encoding="protobuf", context=f.context).log(
            b"", log_time=0
        )
    with pytest.raises(McapCheckError, match="acme.Pose is not foxglove"):
        check_episode(f.path)


@pytest.mark.parametrize(
    ("data", "match"),
    [
        # Field 1 of SceneUpdate is `deletions` (SceneEntityDeletion: 2 type, 3 id).
        (b"\x0a\x05\x12", "not decode as"),  # length 5, 1 byte present
        (b"\x38\x01", "SceneUpdate has fields"),  # unknown field number 7
        (b"\x0d\x00\x00\x00\x00", "SceneUpdate has fields"),  # deletions as fixed32
        (b"\x0a\x02\x1a\x80", "not decode as"),  # inner id length varint cut
        (b"\x0a\x03\x12\x01\x00", r"deletions\[0\] has fields"),  # enum as bytes
        (b"\x0a\x03\x1a\x01\xff", "UTF-8"),
    ],
)
def test_malformed_protobuf_fails(tmp_path, data, match):
    with pytest.raises(McapCheckError, match=match):
        decode_as(SceneUpdate, data)
    assert decode_as(SceneUpdate, b"\x0a\x03\x1a\x01a") == {"deletions": [{"id": "a"}]}
    with Crafted(tmp_path / "bad.mcap") as f:
        raw = foxglove.Channel(
            "/scene/raw",
            schema=SceneUpdate.get_schema(),
            message_encoding="protobuf",
            context=f.context,
        )
        raw.log(data, log_time=0)
    with pytest.raises(McapCheckError, match=f"/scene/raw message 0.*{match}"):
        check_episode(f.path)


def test_string_maps_accept_any_key_but_only_strings(tmp_path):
    with Crafted(tmp_path / "meta.mcap") as f:
        schema = {"type": "object", "additionalProperties": {"type": "string"}}
        channel = foxglove.Channel("/episode/metadata", schema=schema, context=f.context)
        channel.log(b'{"seed": "1"}', log_time=0)
        channel.log(b'{"seed": "1", "outcome": "success"}', log_time=MS)
    check_episode(f.path)
    with Crafted(tmp_path / "bad_meta.mcap") as f:
        channel = foxglove.Channel("/episode/metadata", schema=schema, context=f.context)
        channel.log(b'{"seed": 1}', log_time=0)
    with pytest.raises(McapCheckError, match="seed: expected string"):
        check_episode(f.path)
