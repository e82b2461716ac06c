"""Tests of stages.sim.mcap.writer: bad arguments, options, failures, processes, big meshes."""

from __future__ import annotations

import concurrent.futures
import multiprocessing
from pathlib import Path

import mujoco
import numpy as np
import pytest

from stages.sim.mcap.json_channels import JsonChannelError
from stages.sim.mcap.scene import SceneGeometryError
from stages.sim.mcap.writer import EpisodeWriter, McapWriterError
from tests.stages.sim.mcap.checks import check_episode
from tests.stages.sim.mcap.episode import (
    FRAMES,
    GOAL,
    XML,
    make_model,
    read_messages,
    simulate_episode,
    static_scene,
    vec,
)


def test_nan_becomes_null_and_fields_are_fixed(tmp_path):
    model = make_model()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    path = tmp_path / "nan.mcap"
    with EpisodeWriter(path, model) as w:
        w.write_frame(0.0, data, numeric={"/f": {"a": float("nan"), "b": [1.0, float("inf")]}})
        with pytest.raises(JsonChannelError, match="differ"):
            w.write_frame(0.01, data, numeric={"/f": {"a": 1.0}})
        with pytest.raises(JsonChannelError, match="numeric channels take numbers"):
            w.write_frame(0.02, data, numeric={"/g": {"a": "text"}})
        with pytest.raises(JsonChannelError, match="topic"):
            w.write_json("/tf", 0.03, {"a": 1.0})
        w.write_json("/events", 0.03, {"phase": "lift", "ok": True, "pose": {"x": 1.0}})
    messages = [(topic, m) for topic, _, m in read_messages(path) if not topic.startswith("/s")]
    assert ("/f", {"a": None, "b": [1.0, None]}) in messages
    assert ("/events", {"phase": "lift", "ok": True, "pose": {"x": 1.0}}) in messages
    check_episode(path)


def test_bad_arguments_raise_clear_errors(tmp_path):
    model = make_model()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)  # without it xquat is all zeros: the check refuses such a /tf
    with pytest.raises(McapWriterError, match="'lz4'"):
        EpisodeWriter(tmp_path / "a.mcap", model, compression="gzip")
    with pytest.raises(McapWriterError, match=r"\[1, 5\]"):
        EpisodeWriter(tmp_path / "a.mcap", model, bodies=[0, 1])
    with pytest.raises(SceneGeometryError, match="0..5"):
        EpisodeWriter(tmp_path / "a.mcap", model, geom_groups=(7,))
    with pytest.raises(McapWriterError, match="str to str"):
        EpisodeWriter(tmp_path / "a.mcap", model, metadata={"seed": 3})
    (tmp_path / "exists.mcap").write_bytes(b"x")
    with pytest.raises(McapWriterError, match="overwrite=True"):
        EpisodeWriter(tmp_path / "exists.mcap", model)
    with EpisodeWriter(tmp_path / "b.mcap", model, goal_body=4) as w:
        with pytest.raises(McapWriterError, match="goal"):
            w.write_frame(0.0, data)
        w.write_frame(0.0, data, frames={"goal": GOAL})
        with pytest.raises(McapWriterError, match="greater than"):
            w.write_frame(0.0, data)
        with pytest.raises(McapWriterError, match="clashes"):
            w.write_frame(0.1, data, frames={"tip": GOAL})
    check_episode(tmp_path / "b.mcap")


def test_frames_added_later_compression_options_and_no_channel_leak(tmp_path):
    import foxglove.channel

    model = make_model()
    data = mujoco.MjData(model)
    registry = len(foxglove.channel._channels_by_id)
    for compression in ("lz4", None):
        path = tmp_path / f"{compression}.mcap"
        with EpisodeWriter(path, model, compression=compression) as w:
            for k in range(6):
                mujoco.mj_step(model, data)
                extra = {"marker": ([0.0, 0.0, 0.1 * k], [1.0, 0.0, 0.0, 0.0])} if k >= 3 else None
                w.write_frame(data.time, data, frames=extra, numeric={"/n": {"k": float(k)}})
        report = check_episode(path)
        assert report.compression == ({"lz4"} if compression else {""})
        tfs = [m for topic, _, m in read_messages(path) if topic == "/tf"]
        assert [len(m["transforms"]) for m in tfs] == [5, 5, 5, 6, 6, 6]
        assert vec(tfs[-1]["transforms"][-1]["translation"]) == pytest.approx([0, 0, 0.5])
    assert len(foxglove.channel._channels_by_id) == registry


def test_failed_episode_leaves_no_file(tmp_path):
    model = make_model()
    data = mujoco.MjData(model)
    path = tmp_path / "failed.mcap"
    with pytest.raises(RuntimeError), EpisodeWriter(path, model) as w:
        w.write_frame(0.0, data)
        raise RuntimeError("simulation diverged")
    assert list(tmp_path.iterdir()) == []


def test_two_writers_in_one_process_do_not_share_channels(tmp_path):
    model = make_model()
    data = mujoco.MjData(model)
    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    with EpisodeWriter(a, model, bodies=[1, 2]) as wa, EpisodeWriter(b, model) as wb:
        for k in range(10):
            mujoco.mj_step(model, data)
            wa.write_frame(data.time, data, numeric={"/only/a": {"x": float(k)}})
            if k % 2:
                wb.write_frame(data.time, data, numeric={"/only/b": {"y": float(k)}})
    ra, rb = check_episode(a), check_episode(b)
    assert "/only/b" not in ra.channels and "/only/a" not in rb.channels
    assert ra.channels["/tf"].message_count == 10 and rb.channels["/tf"].message_count == 5
    assert set(ra.frame_ids) == {"base", "link1"}
    assert "collision:tip" not in str(read_messages(a))


def _worker_episode(path: str) -> int:
    seed = int(Path(path).stem.split("_")[1])
    simulate_episode(Path(path), seed=seed)
    return check_episode(path).channels["/tf"].message_count


def test_writes_from_worker_processes(tmp_path):
    paths = [str(tmp_path / f"ep_{i}.mcap") for i in range(3)]
    ctx = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(2, mp_context=ctx) as pool:
        assert list(pool.map(_worker_episode, paths)) == [FRAMES] * 3
    reports = [check_episode(p) for p in paths]
    assert [r.metadata["episode"]["seed"] for r in reports] == ["0", "1", "2"]


def test_large_meshes_are_decimated_for_display(tmp_path):
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.05)  # 5120 faces
    spec = mujoco.MjSpec()
    spec.add_mesh(name="scan", uservert=sphere.vertices.ravel(), userface=sphere.faces.ravel())
    body = spec.worldbody.add_body(name="object", pos=[0, 0, 0.1])
    body.add_freejoint()
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname="scan", contype=0, conaffinity=0)
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    path = tmp_path / "scan.mcap"
    with EpisodeWriter(path, model, max_mesh_faces=500) as w:
        w.write_frame(0.0, data)
    entities, _ = static_scene(path)
    (tri,) = entities["visual:object"]["triangles"]
    assert 400 <= len(tri["indices"]) // 3 <= 500
    radii = np.linalg.norm([vec(p) for p in tri["points"]], axis=1)
    np.testing.assert_allclose(radii, 0.05, rtol=0.05)  # still the sphere


def test_goal_ghost_can_ride_on_a_mocap_goal_body(tmp_path):
    spec = mujoco.MjSpec.from_string(XML)
    marker = spec.worldbody.add_body(name="goal", mocap=True, pos=[0.2, 0.0, 0.12])
    marker.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.005], contype=0, conaffinity=0)
    model = spec.compile()
    data = mujoco.MjData(model)
    obj, goal = model.body("object").id, model.body("goal").id
    path = tmp_path / "mocap_goal.mcap"
    with EpisodeWriter(path, model, goal_body=obj) as w:  # goal_frame "goal" is now a body
        for k in range(5):
            data.mocap_pos[model.body_mocapid[goal]] = [0.2, 0.01 * k, 0.12]
            mujoco.mj_step(model, data)
            w.write_frame(data.time, data)
    report = check_episode(path)
    entities, _ = static_scene(path)
    assert entities["goal"]["frame_id"] == "goal" and "goal" in report.frame_ids
    last_tf = [m for topic, _, m in read_messages(path) if topic == "/tf"][-1]
    (tf,) = [tf for tf in last_tf["transforms"] if tf["child_frame_id"] == "goal"]
    assert vec(tf["translation"]) == pytest.approx([0.2, 0.04, 0.12])
    with pytest.raises(McapWriterError, match="leaves out"):
        EpisodeWriter(tmp_path / "x.mcap", model, goal_body=obj, bodies=[1, 2])
    plain = make_model()  # no goal body: the goal frame must come with the first frame
    with pytest.raises(McapWriterError, match="frames=\\{'goal'"):
        with EpisodeWriter(tmp_path / "y.mcap", plain, goal_body=obj) as w:
            w.write_frame(0.0, mujoco.MjData(plain))
