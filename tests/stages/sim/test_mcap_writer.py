"""Tests of stages.sim.mcap_writer: a tiny MuJoCo episode written, read back and compared."""

from __future__ import annotations

import concurrent.futures
import json
import multiprocessing
import shutil
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest
from mcap.reader import make_reader

from stages.sim.mcap_check import check_mcap
from stages.sim.mcap_json import JsonChannelError
from stages.sim.mcap_proto import decode_message, parse_descriptor_set
from stages.sim.mcap_scene import PLANE_THICKNESS, SceneGeometryError
from stages.sim.mcap_writer import EpisodeWriter, McapWriterError, contacts_from_data

# A hull mesh whose vertices span [0, 0.04]^3 in the object frame (MuJoCo re-centres it).
HULL = " ".join(f"{x} {y} {z}" for x in (0, 0.04) for y in (0, 0.04) for z in (0, 0.04))
XML = f"""
<mujoco model="tiny">
  <option timestep="0.002"/>
  <asset>
    <mesh name="hull" vertex="{HULL}"/>
    <mesh name="tet" vertex="0 0 0  .03 0 0  0 .03 0  0 0 .03"/>
  </asset>
  <worldbody>
    <geom name="floor" type="plane" size="0 0 .05" rgba=".9 .9 .9 1"/>
    <geom name="table" type="box" pos="0 0 .05" size=".3 .3 .05" rgba=".6 .4 .2 1"/>
    <body name="base" pos="0 0 .4">
      <geom type="cylinder" size=".02 .02"/>
      <body name="link1">
        <joint name="j1" type="hinge" axis="0 1 0" range="-1.5 1.5"/>
        <geom type="capsule" fromto="0 0 0 .12 0 0" size=".012"/>
        <body name="tip" pos=".12 0 0">
          <joint name="j2" type="hinge" axis="0 1 0" range="-1.5 1.5"/>
          <geom type="sphere" size=".015"/>
          <geom type="ellipsoid" size=".01 .015 .02" pos=".02 0 0" euler=".3 .2 .1"/>
          <geom type="mesh" mesh="tet" contype="0" conaffinity="0" group="2" rgba="0 0 1 1"/>
        </body>
      </body>
    </body>
    <body name="object" pos=".05 0 .12">
      <freejoint/>
      <geom name="hull_000" type="mesh" mesh="hull" group="3"/>
    </body>
    <body pos="-.1 0 .13">
      <freejoint/>
      <geom type="sphere" size=".02"/>
    </body>
  </worldbody>
  <actuator>
    <position joint="j1" kp="5"/>
    <position joint="j2" kp="2"/>
  </actuator>
</mujoco>
"""
FRAMES, SUBSTEPS = 60, 5
FINGERS = ("ff", "mf", "rf", "lf", "th")  # the hand spec's finger names, used by the layout
LAYOUT = Path(__file__).parents[3] / "assets" / "foxglove" / "dexforge_layout.json"
GOAL = ([0.2, 0.1, 0.12], [np.cos(0.3), 0.0, 0.0, np.sin(0.3)])


def make_model() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(XML)


def quat_xyzw_to_wxyz(q: dict) -> np.ndarray:
    return np.array([q.get("w", 0.0), q.get("x", 0.0), q.get("y", 0.0), q.get("z", 0.0)])


def vec(v: dict) -> np.ndarray:
    return np.array([v.get("x", 0.0), v.get("y", 0.0), v.get("z", 0.0)])


def apply(pos: np.ndarray, quat: np.ndarray, point: np.ndarray) -> np.ndarray:
    out = np.zeros(3)
    mujoco.mju_rotVecQuat(out, point, quat)
    return pos + out


def read_messages(path: Path) -> list[tuple[str, int, dict]]:
    """(topic, log time [ns], decoded message) in file order."""
    out, types = [], {}
    with path.open("rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            if channel.message_encoding == "json":
                out.append((channel.topic, message.log_time, json.loads(message.data)))
                continue
            if schema.id not in types:
                types[schema.id] = parse_descriptor_set(schema.data)
            decoded = decode_message(types[schema.id], schema.name, message.data)
            out.append((channel.topic, message.log_time, decoded))
    return out


def simulate_episode(path: Path, seed: int = 0, **writer_kwargs) -> dict:
    """Simulates FRAMES frames and writes them; returns what was simulated."""
    model = make_model()
    data = mujoco.MjData(model)
    rng = np.random.default_rng(seed)
    obj = model.body("object").id
    record = {"t": [], "xpos": [], "xquat": [], "contacts": [], "geom_xpos": None, "field": []}
    metadata = {"artifact_id": f"test-{seed}", "object": "hull_cube", "seed": str(seed)}
    with EpisodeWriter(path, model, metadata=metadata, goal_body=obj, **writer_kwargs) as w:
        for k in range(FRAMES):
            data.ctrl[:] = 0.6 * np.sin(0.05 * k + np.array([0.0, 1.0])) + 0.01 * rng.normal(size=2)
            for _ in range(SUBSTEPS):
                mujoco.mj_step(model, data)
            contacts = contacts_from_data(model, data, body_filter=[obj])
            force = dict.fromkeys(FINGERS, 0.0) | {"ff": float(contacts.magnitudes.sum())}
            field = {f: rng.random(33) if f == "ff" else np.zeros(33) for f in FINGERS}
            w.write_frame(
                data.time,
                data,
                contacts=contacts,
                numeric={
                    "/fingers/force": force,
                    "/fingers/contact": {f: float(v > 0) for f, v in force.items()},
                    # The channel shapes of stages/sim/episode_mcap.py, which the layout plots.
                    "/tactile/summary": {
                        f"{f}_depth_max": float(v.max()) for f, v in field.items()
                    },
                    "/tactile/field": field,
                    "/joints": {"q": data.qpos[7:9].copy(), "target": data.ctrl.copy()},
                    "/object/goal_error": {
                        "distance": float(np.linalg.norm(data.xpos[obj] - GOAL[0])),
                        "dyaw": 0.1,
                    },
                },
                frames={"goal": GOAL} if k == 0 else None,
            )
            if record["geom_xpos"] is None:
                record["geom_xpos"] = data.geom_xpos.copy()
                record["geom_xmat"] = data.geom_xmat.copy()
            record["t"].append(data.time)
            record["xpos"].append(data.xpos.copy())
            record["xquat"].append(data.xquat.copy())
            record["contacts"].append(contacts)
            record["field"].append(field["ff"])
        w.update_metadata({"outcome": "success", "reason": "settled"})
    record["model"] = model
    return record


@pytest.fixture(scope="module")
def episode(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    path = tmp_path_factory.mktemp("episode") / "episode.mcap"
    return path, simulate_episode(path)


def test_channels_schemas_counts_and_metadata(episode):
    path, _ = episode
    report = check_mcap(path, require_metadata=["artifact_id", "object", "seed", "outcome"])
    ch = report.channels
    assert ch["/tf"] == ("foxglove.FrameTransforms", "protobuf", "protobuf", FRAMES)
    assert ch["/contacts"] == ("foxglove.SceneUpdate", "protobuf", "protobuf", FRAMES)
    for topic in ("/scene/collision", "/scene/visual", "/scene/goal"):
        assert ch[topic] == ("foxglove.SceneUpdate", "protobuf", "protobuf", 1)
    for topic in ("/fingers/force", "/fingers/contact", "/tactile/field", "/joints"):
        assert ch[topic].schema_encoding == "jsonschema" and ch[topic].message_encoding == "json"
        assert ch[topic].message_count == FRAMES
    assert report.compression == {"zstd"}
    assert report.metadata["episode"] == {
        "artifact_id": "test-0",
        "object": "hull_cube",
        "seed": "0",
        "outcome": "success",
        "reason": "settled",
    }
    assert report.metadata["dexforge.writer"]["frames"] == str(FRAMES)
    # The metadata as JSON messages for a Table panel: as known at the first frame, final at the
    # last frame (log times stay in order).
    table = [(t, m) for topic, t, m in read_messages(path) if topic == "/episode/metadata"]
    assert table == [
        (
            round(SUBSTEPS * 0.002 * 1e9),
            {"artifact_id": "test-0", "object": "hull_cube", "seed": "0"},
        ),
        (round(FRAMES * SUBSTEPS * 0.002 * 1e9), report.metadata["episode"]),
    ]
    assert set(report.frame_ids) == {"base", "link1", "tip", "object", "body_5", "goal"}
    assert report.start_time == pytest.approx(SUBSTEPS * 0.002)
    assert report.end_time == pytest.approx(FRAMES * SUBSTEPS * 0.002)
    assert not path.with_name(path.name + ".partial").exists()


def test_tf_matches_simulated_poses(episode):
    path, rec = episode
    tfs = [(t, m) for topic, t, m in read_messages(path) if topic == "/tf"]
    names = ["world", "base", "link1", "tip", "object", "body_5"]
    for k, (t_ns, msg) in enumerate(tfs):
        assert t_ns == round(rec["t"][k] * 1e9)
        by_child = {tf["child_frame_id"]: tf for tf in msg["transforms"]}
        for body in range(1, 6):
            tf = by_child[names[body]]
            assert tf["parent_frame_id"] == "world"
            np.testing.assert_allclose(vec(tf["translation"]), rec["xpos"][k][body], atol=1e-12)
            np.testing.assert_allclose(
                quat_xyzw_to_wxyz(tf["rotation"]), rec["xquat"][k][body], atol=1e-12
            )
        np.testing.assert_allclose(vec(by_child["goal"]["translation"]), GOAL[0])
        np.testing.assert_allclose(quat_xyzw_to_wxyz(by_child["goal"]["rotation"]), GOAL[1])


def _static(path: Path) -> tuple[dict, dict]:
    messages = read_messages(path)
    first_tf = next(m for topic, _, m in messages if topic == "/tf")
    poses = {"world": (np.zeros(3), np.array([1.0, 0, 0, 0]))}
    for tf in first_tf["transforms"]:
        poses[tf["child_frame_id"]] = (vec(tf["translation"]), quat_xyzw_to_wxyz(tf["rotation"]))
    entities = {}
    for topic, _, m in messages:
        if topic.startswith("/scene/"):
            entities.update({e["id"]: e for e in m.get("entities", [])})
    return entities, poses


def _world_centre(entity: dict, primitive: dict, poses: dict) -> np.ndarray:
    body_pos, body_quat = poses[entity["frame_id"]]
    return apply(body_pos, body_quat, vec(primitive["pose"]["position"]))


def test_static_scene_places_every_geom_where_mujoco_has_it(episode):
    path, rec = episode
    model = rec["model"]
    entities, poses = _static(path)
    assert set(entities) == {
        "collision:world", "collision:base", "collision:link1", "collision:tip",
        "collision:object", "collision:body_5", "visual:tip", "goal",
    }  # fmt: skip
    assert all(e["frame_locked"] for e in entities.values())
    gx, gm = rec["geom_xpos"], rec["geom_xmat"].reshape(-1, 3, 3)
    expected = []  # world centres of every drawn primitive, from MuJoCo
    for g in range(model.ngeom):
        if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_PLANE:
            expected.append(gx[g] - gm[g][:, 2] * PLANE_THICKNESS / 2)
        elif model.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE:
            half = model.geom_size[g][1]
            expected += [gx[g], gx[g] + half * gm[g][:, 2], gx[g] - half * gm[g][:, 2]]
        else:
            expected.append(gx[g])
    found = []
    for eid, entity in entities.items():
        if eid == "goal":
            continue
        for kind in ("cubes", "spheres", "cylinders", "triangles"):
            found += [_world_centre(entity, p, poses) for p in entity.get(kind, [])]
    assert len(found) == len(expected)
    for point in found:
        assert min(np.linalg.norm(point - e) for e in expected) < 1e-9, point
    # Capsule: one cylinder as long as the segment plus two end spheres of its radius.
    link = entities["collision:link1"]
    assert vec(link["cylinders"][0]["size"]) == pytest.approx([0.024, 0.024, 0.12])
    assert [vec(s["size"])[0] for s in link["spheres"]] == pytest.approx([0.024, 0.024])
    table = entities["collision:world"]["cubes"]
    assert sorted(vec(c["size"])[2] for c in table) == pytest.approx([PLANE_THICKNESS, 0.1])
    assert entities["visual:tip"]["triangles"][0]["color"] == {"b": 1.0, "a": 1.0}  # blue


def test_mesh_triangles_reproduce_the_hull_in_its_body_frame(episode):
    path, _ = episode
    entities, _ = _static(path)
    for eid in ("collision:object", "goal"):
        tri = entities[eid]["triangles"][0]
        p = vec(tri["pose"]["position"])
        q = quat_xyzw_to_wxyz(tri["pose"]["orientation"])
        pts = np.array([apply(p, q, vec(v)) for v in tri["points"]])  # (V, 3) in the body frame
        np.testing.assert_allclose(pts.min(axis=0), 0.0, atol=1e-6)
        np.testing.assert_allclose(pts.max(axis=0), 0.04, atol=1e-6)
        idx = np.array(tri["indices"])
        assert len(idx) == 36 and idx.min() == 0 and idx.max() == len(pts) - 1  # 12 triangles
    assert entities["goal"]["frame_id"] == "goal"
    assert entities["goal"]["triangles"][0]["color"]["a"] == pytest.approx(0.35)


def test_contact_arrows_follow_contacts(episode):
    path, rec = episode
    contact_msgs = [m for topic, _, m in read_messages(path) if topic == "/contacts"]
    assert any(rec["contacts"][k].magnitudes.size for k in range(FRAMES))
    for k, msg in enumerate(contact_msgs):
        (entity,) = msg["entities"]
        markers = rec["contacts"][k]
        assert entity["frame_id"] == "world" and entity["id"] == "contacts"
        assert len(entity.get("spheres", [])) == len(markers.magnitudes)
        positive = markers.magnitudes[markers.magnitudes > 0]
        arrows = entity.get("arrows", [])
        assert len(arrows) == len(positive)
        lengths = [a["shaft_length"] + a["head_length"] for a in arrows]
        np.testing.assert_allclose(lengths, 0.02 * positive, rtol=1e-12)
        for arrow, normal in zip(arrows, markers.normals[markers.magnitudes > 0], strict=True):
            quat = quat_xyzw_to_wxyz(arrow["pose"]["orientation"])
            axis = apply(np.zeros(3), quat, np.array([1.0, 0.0, 0.0]))
            np.testing.assert_allclose(axis, normal, atol=1e-9)


def test_json_channels_declare_numeric_fields_and_round_trip(episode):
    path, rec = episode
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    schemas = {
        c.topic: json.loads(summary.schemas[c.schema_id].data)
        for c in summary.channels.values()
        if c.message_encoding == "json"
    }
    assert schemas["/fingers/force"]["properties"] == {f: {"type": "number"} for f in FINGERS}
    assert schemas["/tactile/field"]["properties"]["ff"] == {
        "type": "array",
        "items": {"type": "number"},
    }
    field = [m["ff"] for topic, _, m in read_messages(path) if topic == "/tactile/field"]
    np.testing.assert_allclose(field, rec["field"], rtol=1e-8)  # 9 significant digits
    joints = [m for topic, _, m in read_messages(path) if topic == "/joints"]
    assert len(joints[0]["q"]) == 2 and len(joints[0]["target"]) == 2


def test_layout_uses_the_topics_and_fields_the_writer_produces(episode):
    path, _ = episode
    layout = json.loads(LAYOUT.read_text())
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    channels = {c.topic: c for c in summary.channels.values()}
    panels = layout["configById"]
    (three_d,) = [cfg for pid, cfg in panels.items() if pid.startswith("3D!")]
    assert three_d["followTf"] == "world"
    assert set(three_d["topics"]) <= set(channels)
    for pid in [p for p in panels if p.startswith("Plot!")]:
        for series in panels[pid]["paths"]:
            topic, field = series["value"].rsplit(".", 1)
            schema = json.loads(summary.schemas[channels[topic].schema_id].data)
            assert schema["properties"][field] == {"type": "number"}, series["value"]
    (table,) = [cfg for pid, cfg in panels.items() if pid.startswith("Table!")]
    assert table["topicPath"] in channels

    # Every panel in the mosaic has a config, and every config is placed.
    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])

    assert sorted(leaves(layout["layout"])) == sorted(panels)


def test_file_stays_small(episode):
    path, _ = episode
    # Static scene (~2 kB) plus per frame: 6 transforms, a few contact markers and 5 JSON
    # messages (33 random floats) compress to well under 2 kB a frame.
    assert path.stat().st_size / FRAMES < 2000


def test_passes_mcap_doctor(episode):
    path, _ = episode
    exe = Path(sys.executable).with_name("pymcap-cli")
    exe = str(exe) if exe.exists() else shutil.which("pymcap-cli")
    if exe is None:
        pytest.skip("pymcap-cli is not installed (pip install dexforge[test])")
    done = subprocess.run(
        [exe, "doctor", str(path), "--format", "jsonl"], capture_output=True, text=True
    )
    assert done.returncode == 0, done.stdout + done.stderr
    lines = [json.loads(line) for line in done.stdout.splitlines() if line.startswith("{")]
    (summary,) = [line for line in lines if line["type"] == "summary"]
    assert summary["errors"] == 0 and summary["warnings"] == 0 and summary["complete"]
    strict = subprocess.run(
        [exe, "doctor", str(path), "--strict-message-order"], capture_output=True, text=True
    )
    assert strict.returncode == 0, strict.stdout  # log times never go back in the file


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
    check_mcap(path)


def test_bad_arguments_raise_clear_errors(tmp_path):
    model = make_model()
    data = mujoco.MjData(model)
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
    check_mcap(tmp_path / "b.mcap")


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
        report = check_mcap(path)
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
    ra, rb = check_mcap(a), check_mcap(b)
    assert "/only/b" not in ra.channels and "/only/a" not in rb.channels
    assert ra.channels["/tf"].message_count == 10 and rb.channels["/tf"].message_count == 5
    assert set(ra.frame_ids) == {"base", "link1"}
    assert "collision:tip" not in str(read_messages(a))


def _worker_episode(path: str) -> int:
    seed = int(Path(path).stem.split("_")[1])
    simulate_episode(Path(path), seed=seed)
    return check_mcap(path).channels["/tf"].message_count


def test_writes_from_worker_processes(tmp_path):
    paths = [str(tmp_path / f"ep_{i}.mcap") for i in range(3)]
    ctx = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(2, mp_context=ctx) as pool:
        assert list(pool.map(_worker_episode, paths)) == [FRAMES] * 3
    reports = [check_mcap(p) for p in paths]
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
    entities, _ = _static(path)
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
    report = check_mcap(path)
    entities, _ = _static(path)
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
