"""The shipped Menagerie Shadow Hand spec (assets/hands/menagerie_shadow_right) on the model in
../shared/hands/menagerie_shadow_hand; skipped when that folder is absent."""

import mujoco
import numpy as np
import pytest
import yaml

from stages.sim.hand_spec import HAND_ROOT, load_hand_spec
from stages.sim.scene import build_scene
from tests.stages.shadow_hand import shadow_hand_dir

FOLDER = shadow_hand_dir()
pytestmark = pytest.mark.skipif(FOLDER is None, reason="Menagerie Shadow Hand not found")


@pytest.fixture()
def spec(monkeypatch):
    monkeypatch.setenv("DEXFORGE_SHARED", str(FOLDER.parents[1]))
    return load_hand_spec("menagerie_shadow_right")


def test_the_action_is_22_joint_targets_on_18_actuators(spec):
    assert spec.n_action == 28 and len(spec.finger_actuators) == 18 and not spec.direct
    m = spec.coupling_matrix()
    joints = list(spec.finger_joints)
    for f in ("FF", "MF", "RF", "LF"):  # J1 + J2 through the rh_A_xxJ0 tendon
        row = m[list(spec.finger_actuators).index(f"rh_A_{f}J0")]
        assert row[joints.index(f"rh_{f}J1")] == row[joints.index(f"rh_{f}J2")] == 1.0
        assert row.sum() == 2.0
    assert np.count_nonzero(m) == 22  # every joint driven once
    ctrl = np.linspace(0.1, 0.9, 18)
    np.testing.assert_allclose(spec.finger_ctrl(spec.finger_q(ctrl)), ctrl, atol=1e-12)


def test_the_mounted_palm_sits_where_dexforges_does_with_pads_and_gains(spec):
    scene = build_scene(spec, None)  # raises if the hand touches anything at reset
    ref = build_scene(load_hand_spec("dexforge_left"), None)
    d, d_ref = mujoco.MjData(scene.model), mujoco.MjData(ref.model)
    scene.reset(d)
    ref.reset(d_ref)
    np.testing.assert_allclose(d.xpos[scene.palm_body_id], d_ref.xpos[ref.palm_body_id], atol=1e-6)
    np.testing.assert_allclose(d.xmat[scene.palm_body_id], d_ref.xmat[ref.palm_body_id], atol=1e-6)
    # the added pad sites face the palm side: with the fingers straight, world -z (palm down);
    # the thumb's faces the fingers, as dexforge's does
    for site in scene.pad_site_ids[:4]:
        np.testing.assert_allclose(d.site_xmat[site].reshape(3, 3)[:, 2], [0, 0, -1], atol=0.05)
    right = build_scene(load_hand_spec("dexforge_right"), None)  # (dexforge_left is mirrored)
    d_right = mujoco.MjData(right.model)
    right.reset(d_right)
    z = d.site_xmat[scene.pad_site_ids[4]].reshape(3, 3)[:, 2]
    assert z @ d_right.site_xmat[right.pad_site_ids[4]].reshape(3, 3)[:, 2] > 0.9
    aid = scene.model.actuator("rh_A_FFJ0").id
    raw = mujoco.MjModel.from_xml_path(str(FOLDER / "right_hand.xml"))
    raw_id = raw.actuator("rh_A_FFJ0").id
    assert scene.model.actuator_gainprm[aid, 0] == pytest.approx(
        3 * raw.actuator_gainprm[raw_id, 0]
    )
    assert scene.model.actuator_forcerange[aid, 1] == pytest.approx(
        2 * raw.actuator_forcerange[raw_id, 1]
    )


def test_reset_puts_tendon_driven_joints_at_the_pose_and_holds_it(spec):
    scene = build_scene(spec, None)
    d = mujoco.MjData(scene.model)
    q = spec.pose_vector("neutral")
    scene.reset(d, q=q)
    np.testing.assert_allclose(d.qpos[scene.finger_qpos_adr], q)
    for _ in range(250):
        mujoco.mj_step(scene.model, d)
    np.testing.assert_allclose(d.qpos[scene.finger_qpos_adr], q, atol=0.02)


def test_mounted_at_the_palm_the_wrist_carries_the_hand_without_forearm_or_own_wrist(
    spec, tmp_path
):
    """mount.body: rh_palm drops the forearm's geoms and mass and the hand's WRJ1/WRJ2 (and
    their actuators); the palm sits where the forearm mount put it (mount.pos/quat of the
    palm turned into the forearm's pose)."""
    assert spec.mount_strip == ("rh_forearm", "rh_wrist", "rh_palm")
    scene = build_scene(spec, None)
    m = scene.model
    raw = mujoco.MjModel.from_xml_path(str(FOLDER / "right_hand.xml"))
    root = m.body("rh_forearm").id
    assert m.body_subtreemass[root] == pytest.approx(raw.body("rh_palm").subtreemass[0], abs=1e-3)
    assert raw.body("rh_forearm").subtreemass[0] > 3.5  # what the wrist carried before
    names = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(m.njnt)}
    assert not names & {"rh_WRJ1", "rh_WRJ2"}
    acts = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, a) for a in range(m.nu)}
    assert not acts & {"rh_A_WRJ1", "rh_A_WRJ2"} and m.nu == 6 + 18
    for body in ("rh_forearm", "rh_wrist"):
        assert m.body_geomnum[m.body(body).id] == 0
    raw_yaml = yaml.safe_load((HAND_ROOT / "menagerie_shadow_right" / "hand.yaml").read_text())
    raw_yaml["mjcf"] = str(FOLDER / "right_hand.xml")
    raw_yaml["mount"] = {"pos": [0.0, 0.01, -0.24701], "quat": [0.70710678, 0, 0, -0.70710678]}
    path = tmp_path / "hand.yaml"
    path.write_text(yaml.safe_dump(raw_yaml))
    forearm = build_scene(load_hand_spec(path), None)
    d, d_f = mujoco.MjData(m), mujoco.MjData(forearm.model)
    scene.reset(d)
    forearm.reset(d_f)
    palm, palm_f = scene.palm_body_id, forearm.palm_body_id
    np.testing.assert_allclose(d.xpos[palm], d_f.xpos[palm_f], atol=1e-6)
    np.testing.assert_allclose(d.xmat[palm], d_f.xmat[palm_f], atol=1e-6)
    np.testing.assert_allclose(spec.mount_pos, [0.0, 0.01, -0.24701], atol=1e-9)
