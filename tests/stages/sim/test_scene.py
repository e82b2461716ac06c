"""Tests of stages.sim.scene: determinism, placement, parameters, errors."""

from pathlib import Path

import mujoco
import numpy as np
import pytest

from stages.sim.hand_spec import load_hand_spec
from stages.sim.scene import SceneError, SimParams, TableParams, build_scene

BOX = """<mujoco model="box"><compiler angle="radian" meshdir="."/><worldbody>
<body name="object"><freejoint name="object_free"/>
<inertial pos="0 0 0" mass="0.2" diaginertia="2e-4 2e-4 2e-4"/>
<geom name="visual" type="box" size="0.03 0.03 0.05" group="2" contype="0" conaffinity="0"
      density="0"/>
<geom name="hull_000" type="box" size="0.03 0.02 0.04" pos="0 0 0.01" group="3" density="0"
      friction="0.9 0.005 0.0001"/></body></worldbody></mujoco>"""


@pytest.fixture(scope="module")
def box_xml(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("box") / "object.xml"
    path.write_text(BOX)
    return path


@pytest.fixture(scope="module")
def right():
    return load_hand_spec("dexforge_right")


def _model_bytes(model: mujoco.MjModel) -> bytes:
    buf = np.zeros(mujoco.mj_sizeModel(model), dtype=np.uint8)
    mujoco.mj_saveModel(model, None, buf)
    return buf.tobytes()


def test_same_params_give_identical_models(right, box_xml):
    a = build_scene(right, box_xml)
    b = build_scene(right, box_xml)
    assert _model_bytes(a.model) == _model_bytes(b.model)
    c = build_scene(right, box_xml, table=TableParams(friction=(0.3, 0.005, 0.0001)))
    assert _model_bytes(a.model) != _model_bytes(c.model)


def test_object_rests_on_the_table(right, box_xml):
    table = TableParams(height=0.5)
    scene = build_scene(right, box_xml, table=table, object_xy=(0.05, -0.02))
    model, data = scene.model, mujoco.MjData(scene.model)
    scene.reset(data)
    hull = model.geom("object/hull_000").id
    bottom = data.geom_xpos[hull, 2] - model.geom_size[hull, 2]
    assert bottom == pytest.approx(0.5, abs=1e-9)  # the hull, not the visual box, touches
    assert scene.table_top == pytest.approx(0.5)
    start = data.qpos[scene.object_qpos_adr : scene.object_qpos_adr + 3].copy()
    np.testing.assert_allclose(start, [0.05, -0.02, 0.5 + 0.03], atol=1e-9)
    for _ in range(250):
        mujoco.mj_step(model, data)
    end = data.qpos[scene.object_qpos_adr : scene.object_qpos_adr + 3]
    np.testing.assert_allclose(end, start, atol=1e-3)  # it settles, it does not fall or jump


def test_table_friction_governs_object_contacts(right, box_xml):
    for mu in (1.0, 0.3):  # DexMove's seen surface A and unseen surface B
        scene = build_scene(right, box_xml, table=TableParams(friction=(mu, 0.005, 0.0001)))
        data = mujoco.MjData(scene.model)
        scene.reset(data)
        for _ in range(5):
            mujoco.mj_step(scene.model, data)
        table = [i for i in range(data.ncon) if scene.table_geom_id in data.contact.geom[i]]
        assert table
        for i in table:
            assert data.contact.friction[i][0] == pytest.approx(mu)


def test_sim_params_are_applied(right):
    sim = SimParams(timestep=0.001, cone="elliptic", impratio=10.0, iterations=20)
    opt = build_scene(right, None, sim=sim).model.opt
    assert opt.timestep == 0.001 and opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
    assert opt.impratio == 10.0 and opt.iterations == 20


def test_indices(right, box_xml):
    scene = build_scene(right, box_xml)
    model = scene.model
    assert [model.body(i).name for i in scene.tip_body_ids] == [
        "ffdistal",
        "mfdistal",
        "rfdistal",
        "lfdistal",
        "thdistal",
    ]
    assert model.joint(int(model.body_jntadr[scene.object_body_id])).type == 0  # free
    assert scene.goal_mocap_id == 0
    assert build_scene(right, box_xml, goal=False).goal_mocap_id == -1
    assert build_scene(right, None).object_body_id == -1
    goal_geom = model.geom("goal_marker")
    assert goal_geom.contype == 0 and goal_geom.conaffinity == 0


def test_bad_inputs(right, tmp_path):
    with pytest.raises(SceneError, match="cone must be one of \\['elliptic', 'pyramidal'\\]"):
        SimParams(cone="round")
    with pytest.raises(SceneError, match="table height"):
        TableParams(height=-1.0)
    with pytest.raises(SceneError, match="does not exist"):
        build_scene(right, tmp_path / "missing.xml")
    bad = tmp_path / "object.xml"
    bad.write_text(
        "<mujoco><worldbody><body name='thing'><geom size='0.01'/></body></worldbody></mujoco>"
    )
    with pytest.raises(SceneError, match="no body 'object'; bodies: \\['thing'\\]"):
        build_scene(right, bad)
