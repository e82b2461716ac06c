"""Tests of stages.sim.mcap.writer: a tiny MuJoCo episode written, read back and compared."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest
from mcap.reader import make_reader

from stages.sim.mcap.scene import PLANE_THICKNESS
from tests.stages.sim.mcap.checks import check_episode
from tests.stages.sim.mcap.episode import (
    FINGERS,
    FRAMES,
    GOAL,
    LAYOUT,
    SUBSTEPS,
    apply,
    quat_xyzw_to_wxyz,
    read_messages,
    simulate_episode,
    static_scene,
    vec,
)


@pytest.fixture(scope="module")
def episode(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    path = tmp_path_factory.mktemp("episode") / "episode.mcap"
    return path, simulate_episode(path)


def test_channels_schemas_counts_and_metadata(episode):
    path, _ = episode
    report = check_episode(path, require_metadata=["artifact_id", "object", "seed", "outcome"])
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


def _world_centre(entity: dict, primitive: dict, poses: dict) -> np.ndarray:
    body_pos, body_quat = poses[entity["frame_id"]]
    return apply(body_pos, body_quat, vec(primitive["pose"]["position"]))


def test_static_scene_places_every_geom_where_mujoco_has_it(episode):
    path, rec = episode
    model = rec["model"]
    entities, poses = static_scene(path)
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
    entities, _ = static_scene(path)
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
    assert exe, "pymcap-cli is not installed (pip install -e '.[test]')"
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
