"""Tests of stages.sim.mcap_check on files from the writer and on deliberately broken files."""

from __future__ import annotations

from pathlib import Path

import foxglove
import mujoco
import pytest
from foxglove.channels import FrameTransformsChannel, SceneUpdateChannel
from foxglove.messages import FrameTransform, FrameTransforms, SceneEntity, SceneUpdate, Timestamp
from mcap.writer import Writer as RawWriter

from stages.sim.mcap_check import McapCheckError, check_mcap
from stages.sim.mcap_writer import EpisodeWriter, contacts_from_data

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


def tf(parent: str, child: str, t_ns: int) -> FrameTransforms:
    stamp = Timestamp(sec=t_ns // 10**9, nsec=t_ns % 10**9)
    return FrameTransforms(
        transforms=[FrameTransform(timestamp=stamp, parent_frame_id=parent, child_frame_id=child)]
    )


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
    report = check_mcap(write_episode(tmp_path / "ok.mcap"), require_topics=["/tf", "/f"])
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
        check_mcap(tmp_path / "absent.mcap")
    good = write_episode(tmp_path / "ok.mcap")
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    with pytest.raises(McapCheckError, match="cut.mcap"):
        check_mcap(cut)
    text = tmp_path / "text.mcap"
    text.write_text("not an mcap file")
    with pytest.raises(McapCheckError, match="unreadable"):
        check_mcap(text)


def test_requirements_name_what_is_missing(tmp_path):
    path = write_episode(tmp_path / "ok.mcap", frames=3)
    with pytest.raises(McapCheckError, match="/fingers/force"):
        check_mcap(path, require_topics=["/fingers/force"])
    with pytest.raises(McapCheckError, match="outcome"):
        check_mcap(path, require_metadata=["seed", "outcome"])


def test_entity_on_unpublished_frame_fails(tmp_path):
    with Crafted(tmp_path / "ghost.mcap") as f:
        f.tf.log(tf("world", "hand", 0), log_time=0)
        f.scene.log(entity_on("ghost"), log_time=0)
    with pytest.raises(McapCheckError, match="'ghost'.*not reachable"):
        check_mcap(f.path)


def test_frame_must_exist_at_the_entity_time(tmp_path):
    with Crafted(tmp_path / "late.mcap") as f:
        f.scene.log(entity_on("hand"), log_time=5 * MS)
        f.tf.log(tf("world", "hand", 10 * MS), log_time=10 * MS)
    with pytest.raises(McapCheckError, match=r"t=0\.005000"):
        check_mcap(f.path)
    with Crafted(tmp_path / "same_time.mcap") as f:  # same time, any order: fine
        f.scene.log(entity_on("hand"), log_time=5 * MS)
        f.tf.log(tf("world", "hand", 5 * MS), log_time=5 * MS)
    check_mcap(f.path)


def test_chains_resolve_and_cycles_do_not_hang(tmp_path):
    with Crafted(tmp_path / "chain.mcap") as f:
        f.tf.log(tf("world", "palm", 0), log_time=0)
        f.tf.log(tf("palm", "tip", 0), log_time=0)
        f.scene.log(entity_on("tip"), log_time=MS)
    assert check_mcap(f.path).frame_ids == ("palm", "tip")
    with Crafted(tmp_path / "cycle.mcap") as f:
        f.tf.log(tf("b", "a", 0), log_time=0)
        f.tf.log(tf("a", "b", 0), log_time=0)
        f.scene.log(entity_on("a"), log_time=MS)
    with pytest.raises(McapCheckError, match="'a'"):
        check_mcap(f.path)


def test_time_going_back_on_a_channel_fails(tmp_path):
    with Crafted(tmp_path / "back.mcap") as f:
        f.tf.log(tf("world", "hand", 10 * MS), log_time=10 * MS)
        f.tf.log(tf("world", "hand", 5 * MS), log_time=5 * MS)
    with pytest.raises(McapCheckError, match="/tf message 1.*goes back"):
        check_mcap(f.path)


def test_tf_stamp_must_equal_log_time(tmp_path):
    with Crafted(tmp_path / "stamp.mcap") as f:
        f.tf.log(tf("world", "hand", 3 * MS), log_time=4 * MS)
    with pytest.raises(McapCheckError, match="stamp differs"):
        check_mcap(f.path)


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
        McapCheckError, match="/raw_tf.*does not decode as foxglove.FrameTransforms"
    ):
        check_mcap(f.path)


@pytest.mark.parametrize(
    ("payload", "match"),
    [
        (b'{"x": "fast"}', "expected number"),
        (b'{"x": 1, "y": 2}', "extra"),
        (b"{x", "invalid JSON"),
    ],
)
def test_json_against_its_schema(tmp_path, payload, match):
    with Crafted(tmp_path / "json.mcap") as f:
        schema = {"type": "object", "properties": {"x": {"type": "number"}}, "required": ["x"]}
        channel = foxglove.Channel("/plot", schema=schema, context=f.context)
        channel.log(b'{"x": 1.5}', log_time=0)
        channel.log(payload, log_time=MS)
    with pytest.raises(McapCheckError, match=f"/plot message 1.*{match}"):
        check_mcap(f.path)


def test_unknown_encoding_fails(tmp_path):
    path = tmp_path / "ros.mcap"
    with path.open("wb") as stream:
        raw = RawWriter(stream)
        raw.start()
        schema = raw.register_schema("std_msgs/String", "ros2msg", b"string data")
        channel = raw.register_channel("/chatter", "cdr", schema)
        raw.add_message(channel, log_time=0, data=b"\x00" * 8, publish_time=0)
        raw.finish()
    with pytest.raises(McapCheckError, match="/chatter: encoding"):
        check_mcap(path)


def test_string_maps_accept_any_key_but_only_strings(tmp_path):
    with Crafted(tmp_path / "meta.mcap") as f:
        schema = {"type": "object", "additionalProperties": {"type": "string"}}
        channel = foxglove.Channel("/episode/metadata", schema=schema, context=f.context)
        channel.log(b'{"seed": "1"}', log_time=0)
        channel.log(b'{"seed": "1", "outcome": "success"}', log_time=MS)
    check_mcap(f.path)
    with Crafted(tmp_path / "bad_meta.mcap") as f:
        channel = foxglove.Channel("/episode/metadata", schema=schema, context=f.context)
        channel.log(b'{"seed": 1}', log_time=0)
    with pytest.raises(McapCheckError, match="seed: expected string"):
        check_mcap(f.path)
