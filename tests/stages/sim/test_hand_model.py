"""Model tests of the shipped hands, in the Menagerie manner."""

import warnings
from pathlib import Path

import mujoco
import numpy as np
import pytest

from stages.sim.hand_mirror import mirror_hand_xml
from stages.sim.hand_spec import HAND_ROOT, load_hand_spec
from stages.sim.scene import build_scene

HANDS = ["dexforge_right", "dexforge_left"]
BOX = """<mujoco model="box"><compiler angle="radian" meshdir="."/><worldbody>
<body name="object"><freejoint name="object_free"/>
<inertial pos="0 0 0" mass="0.2" diaginertia="2e-4 2e-4 2e-4"/>
<geom name="hull_000" type="box" size="0.03 0.03 0.04" group="3" density="0"
      friction="0.8 0.005 0.0001"/></body></worldbody></mujoco>"""


@pytest.fixture(scope="module")
def box_xml(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("box") / "object.xml"
    path.write_text(BOX)
    return path


@pytest.mark.parametrize("name", HANDS)
def test_folder_layout_and_standalone_compile(name):
    folder = HAND_ROOT / name
    for f in ("README.md", "CHANGELOG.md", "hand.yaml", "scene.xml", f"{name}.xml"):
        assert (folder / f).is_file(), f
    assert "include" in (folder / "scene.xml").read_text()
    for xml in (f"{name}.xml", "scene.xml"):
        model = mujoco.MjModel.from_xml_path(str(folder / xml))
        assert model.nbody > 20


def test_left_hand_is_the_generated_mirror():
    text = mirror_hand_xml(HAND_ROOT / "dexforge_right" / "dexforge_right.xml")
    assert text == (HAND_ROOT / "dexforge_left" / "dexforge_left.xml").read_text(), (
        "regenerate with python -m stages.sim.hand_mirror"
    )


@pytest.mark.parametrize("name", HANDS)
def test_actuators_in_documented_order(name):
    spec = load_hand_spec(name)
    scene = build_scene(spec, None)
    model = scene.model
    assert model.nu == 28 and len(scene.actuator_ids) == 28
    names = [model.actuator(i).name for i in scene.actuator_ids]
    assert names == [f"A_{n}" for n in spec.action_layout()]
    for act, joint in zip(scene.actuator_ids, spec.action_layout(), strict=True):
        assert model.actuator_trnid[act, 0] == model.joint(joint).id
    if name == "dexforge_right":  # the hand's own order is the action order
        np.testing.assert_array_equal(scene.actuator_ids, np.arange(28))


@pytest.mark.parametrize("name", HANDS)
def test_masses_and_inertias_are_plausible(name):
    scene = build_scene(load_hand_spec(name), None)
    model = scene.model
    hand_mass = model.body_subtreemass[scene.palm_body_id]
    assert 0.5 < hand_mass < 1.5  # Shadow hand without forearm: about 0.7-1 kg
    tips = model.body_mass[scene.tip_body_ids]
    assert np.all((tips > 0.005) & (tips < 0.03))
    hand = model.body_rootid == model.body_rootid[scene.palm_body_id]
    assert np.all(model.body_inertia[hand] > 0)


@pytest.mark.parametrize("name", HANDS)
def test_every_finger_joint_moves_within_its_limits(name):
    spec = load_hand_spec(name)
    scene = build_scene(spec, None)
    model, data = scene.model, mujoco.MjData(scene.model)
    lo, hi = np.array([spec.joint_ranges[j] for j in spec.finger_joints]).T
    neutral = spec.pose_vector("neutral")
    for target, tracks in ((hi, False), (lo, True), (neutral, True)):
        scene.reset(data)
        action = scene.pose_ctrl(mujoco.MjData(model), target)
        scene.set_action(data, action)
        worst = 0.0
        for _ in range(400):
            mujoco.mj_step(model, data)
            q = data.qpos[scene.finger_qpos_adr]
            worst = max(worst, float(np.max(np.maximum(q - hi, lo - q))))
        assert worst < 0.02  # soft limits: at most ~1 degree past a limit
        if not tracks:  # a full fist: fingers rest on the palm and on each other
            continue
        err = np.abs(data.qpos[scene.finger_qpos_adr] - target)
        moved = np.abs(target - spec.pose_vector("open")) > 0.05
        assert np.median(err[moved]) < 0.03, dict(
            zip(spec.finger_joints, err.round(3), strict=True)
        )
        assert np.all(err < 0.35), dict(zip(spec.finger_joints, err.round(3), strict=True))


@pytest.mark.parametrize("name", HANDS)
def test_pads_face_the_palm_side(name):
    spec = load_hand_spec(name)
    scene = build_scene(spec, None)
    model, data = scene.model, mujoco.MjData(scene.model)
    scene.reset(data)
    palm_normal = -data.xmat[scene.palm_body_id].reshape(3, 3)[:, 1]  # palm faces -y
    normals = data.site_xmat[scene.pad_site_ids].reshape(-1, 3, 3)[:, :, 2]
    assert np.all(normals[:4] @ palm_normal > 0.99)
    # flexing each finger's distal joint moves its pad along the pad normal
    q0 = spec.pose_vector("open")
    for f, finger in enumerate(spec.fingers):
        q = q0.copy()
        q[spec.finger_joint_indices(finger.name)[-1]] += 0.05
        before = data.site_xpos[scene.pad_site_ids[f]].copy()
        data.qpos[scene.finger_qpos_adr] = q
        mujoco.mj_kinematics(model, data)
        step = data.site_xpos[scene.pad_site_ids[f]] - before
        assert step @ normals[f] > 0.6 * np.linalg.norm(step), finger.name
        data.qpos[scene.finger_qpos_adr] = q0
        mujoco.mj_kinematics(model, data)


@pytest.mark.parametrize("name", HANDS)
def test_wrist_tracks_without_oscillating(name):
    scene = build_scene(load_hand_spec(name), None)
    model, data = scene.model, mujoco.MjData(scene.model)
    scene.reset(data)
    action = scene.pose_ctrl(mujoco.MjData(model), scene.hand.pose_vector("open"))
    action[2] = 0.05
    scene.set_action(data, action)
    z = []
    for _ in range(300):
        mujoco.mj_step(model, data)
        z.append(data.qpos[scene.wrist_qpos_adr[2]])
    z = np.array(z)
    assert z.max() < 0.05 * 1.05  # overshoot under 5 %
    assert abs(z[-1] - 0.05) < 1e-3  # settled within 0.6 s
    arrived = np.argmax(z > 0.0495)
    assert arrived > 0 and np.all(np.abs(z[arrived:] - 0.05) < 2e-3)  # no ringing


@pytest.mark.parametrize("name", HANDS)
def test_random_control_with_object_is_stable(name, box_xml):
    scene = build_scene(load_hand_spec(name), box_xml)
    model, data = scene.model, mujoco.MjData(scene.model)
    scene.reset(data)
    rng = np.random.default_rng(0)
    lo, hi = model.actuator_ctrlrange[scene.actuator_ids].T
    lo[:3], hi[:3] = [-0.05, -0.05, -0.1], [0.05, 0.05, 0.0]  # sweep over and into the object
    lo[3:6], hi[3:6] = -0.3, 0.3
    touched = 0
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for step in range(1000):  # 2 s at 2 ms
            if step % 50 == 0:
                scene.set_action(data, rng.uniform(lo, hi))
            mujoco.mj_step(model, data)
            touched += data.ncon > 4
    assert all(w.number == 0 for w in data.warning), [w.number for w in data.warning]
    assert np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel))
    assert np.abs(data.qvel).max() < 50
    assert touched > 0  # the hand did interact with the object or the table
    z = data.qpos[scene.object_qpos_adr + 2]
    assert scene.table_top < z < scene.table_top + 0.2  # on the table, not through it
