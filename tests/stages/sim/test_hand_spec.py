"""Tests of stages.sim.hand_spec: loading, validation errors, action layout helpers."""

from pathlib import Path

import mujoco
import numpy as np
import pytest
import yaml

from stages.sim.hand_spec import (
    HAND_ROOT,
    HandSpecError,
    PadSpec,
    available_hands,
    load_hand_spec,
)
from stages.sim.scene import build_scene

SHADOW_FINGER_JOINTS = (
    [f"FFJ{i}" for i in (4, 3, 2, 1)]
    + [f"MFJ{i}" for i in (4, 3, 2, 1)]
    + [f"RFJ{i}" for i in (4, 3, 2, 1)]
    + [f"LFJ{i}" for i in (5, 4, 3, 2, 1)]
    + [f"THJ{i}" for i in (5, 4, 3, 2, 1)]
)


def _spec_copy(tmp_path: Path, name: str = "dexforge_right", **changes) -> Path:
    raw = yaml.safe_load((HAND_ROOT / name / "hand.yaml").read_text())
    raw["mjcf"] = str(HAND_ROOT / name / raw["mjcf"])
    raw.update(changes)
    path = tmp_path / "hand.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


def test_shipped_hands_are_listed():
    assert {"dexforge_right", "dexforge_left"} <= set(available_hands())


@pytest.mark.parametrize("name", ["dexforge_right", "dexforge_left"])
def test_action_layout_is_shadow_like(name):
    spec = load_hand_spec(name)
    assert spec.n_action == 28
    layout = spec.action_layout()
    assert layout[:6] == ("wrist_tx", "wrist_ty", "wrist_tz", "wrist_rx", "wrist_ry", "wrist_rz")
    assert list(layout[6:]) == SHADOW_FINGER_JOINTS
    assert list(spec.finger_joints) == SHADOW_FINGER_JOINTS
    assert spec.finger_names == ("ff", "mf", "rf", "lf", "th")
    assert spec.pad.n_markers == 33
    assert spec.has_wrist == (name == "dexforge_right")


def test_load_by_path_equals_by_name():
    assert load_hand_spec(HAND_ROOT / "dexforge_right" / "hand.yaml") == load_hand_spec(
        "dexforge_right"
    )


def test_indices_and_masks():
    spec = load_hand_spec("dexforge_right")
    np.testing.assert_array_equal(spec.finger_action_indices("th"), [23, 24, 25, 26, 27])
    np.testing.assert_array_equal(spec.finger_joint_indices("lf"), [12, 13, 14, 15, 16])
    mask = spec.finger_mask_to_action_mask([True, False, False, False, True])
    assert mask.sum() == 9 and not mask[:6].any() and mask[6:10].all() and mask[23:].all()
    assert spec.finger_mask_to_action_mask([0] * 5, wrist=True).sum() == 6
    with pytest.raises(HandSpecError, match="5 fingers"):
        spec.finger_mask_to_action_mask([1, 0])
    with pytest.raises(HandSpecError, match="fingers: \\['ff'"):
        spec.finger_index("pinky")


def test_pose_vectors_are_in_range():
    spec = load_hand_spec("dexforge_right")
    for pose in ("open", "neutral"):
        q = spec.pose_vector(pose)
        lo, hi = np.array([spec.joint_ranges[j] for j in spec.finger_joints]).T
        assert q.shape == (22,) and np.all(q >= lo) and np.all(q <= hi)
    assert spec.pose_vector("neutral").sum() > spec.pose_vector("open").sum()


def test_missing_body_is_named_with_the_available_ones(tmp_path):
    raw = yaml.safe_load((HAND_ROOT / "dexforge_right" / "hand.yaml").read_text())
    raw["fingers"][2]["tip_body"] = "rfdistl"
    path = _spec_copy(tmp_path, fingers=raw["fingers"])
    with pytest.raises(HandSpecError) as err:
        load_hand_spec(path)
    msg = str(err.value)
    assert "fingers[2].tip_body" in msg and "'rfdistl'" in msg
    assert "available bodys: wrist, palm, ffknuckle" in msg and "rfdistal" in msg
    assert "\n" not in msg


def test_other_spec_errors(tmp_path):
    with pytest.raises(
        HandSpecError, match="unknown key 'colour'; valid keys: control, fingers, mjcf"
    ):
        load_hand_spec(_spec_copy(tmp_path, colour="red"))
    with pytest.raises(HandSpecError, match="joint 'XXJ1'.*available joints: wrist_tx"):
        load_hand_spec(_spec_copy(tmp_path, wrist={"joints": ["XXJ1"] * 6}))
    with pytest.raises(HandSpecError, match="outside the joint range"):
        load_hand_spec(_spec_copy(tmp_path, poses={"open": {"FFJ3": 3.0}}))
    with pytest.raises(HandSpecError, match="no hand 'nope'.*dexforge_right"):
        load_hand_spec("nope")


TENDON_HAND = """<mujoco model="two_link_finger">
  <compiler angle="degree"/>
  <worldbody>
    <body name="base">
      <geom type="box" size="0.03 0.01 0.03" mass="0.2"/>
      <body name="prox" pos="0 0 0.03">
        <joint name="J2" axis="1 0 0" range="0 90" armature="0.001"/>
        <geom type="capsule" fromto="0 0 0 0 0 0.04" size="0.009" mass="0.03"/>
        <body name="dist" pos="0 0 0.04">
          <joint name="J1" axis="1 0 0" range="0 90" armature="0.001"/>
          <geom type="capsule" fromto="0 0 0 0 0 0.02" size="0.008" mass="0.01"/>
          <site name="pad" pos="0 -0.008 0.01" quat="0.5 0.5 -0.5 0.5"/>
        </body>
      </body>
    </body>
  </worldbody>
  <tendon><fixed name="J0"><joint joint="J1" coef="1"/><joint joint="J2" coef="1"/></fixed></tendon>
  <actuator><position name="A_J0" tendon="J0" kp="1" ctrlrange="0 3.1"/></actuator>
</mujoco>
"""


def test_wristless_tendon_coupled_hand_is_mounted(tmp_path):
    """A foreign MJCF (degrees, no wrist, one tendon actuator) plugs in through its spec."""
    (tmp_path / "finger.xml").write_text(TENDON_HAND)
    spec_path = tmp_path / "hand.yaml"
    spec_path.write_text(
        yaml.safe_dump(
            {
                "name": "two_link",
                "mjcf": "finger.xml",
                "root_body": "base",
                "palm_body": "base",
                "fingers": [
                    {
                        "name": "ff",
                        "joints": ["J2", "J1"],
                        "tip_body": "dist",
                        "pad_site": "pad",
                        "actuators": ["A_J0"],
                    }
                ],
                "poses": {"neutral": {"J1": 0.3, "J2": 0.3}},
                "thumb": "ff",
            }
        )
    )
    spec = load_hand_spec(spec_path)
    # the action is joint space: one target per joint, the tendon's target their sum
    assert spec.n_action == 8 and spec.action_layout()[6:] == ("J2", "J1")
    assert not spec.direct and spec.coupling_matrix().tolist() == [[1.0, 1.0]]
    scene = build_scene(spec, None, goal=False)
    model, data = scene.model, mujoco.MjData(scene.model)
    assert model.nu == 7
    scene.reset(data, q=spec.pose_vector("neutral"))
    # the start pose puts both tendon-driven joints where the spec says, not at 0
    np.testing.assert_allclose(data.qpos[scene.finger_qpos_adr], [0.3, 0.3])
    assert data.ctrl[scene.actuator_ids[6]] == pytest.approx(0.6)
    action = scene.pose_ctrl(mujoco.MjData(model), spec.pose_vector("neutral"))
    np.testing.assert_allclose(action[6:], [0.3, 0.3])
    assert scene.action_ctrl(action)[6] == pytest.approx(0.6)  # the tendon target: J1 + J2
    lo, hi = scene.action_range()  # coupled joints clip to their joint ranges
    np.testing.assert_allclose([lo[6:], hi[6:]], [[0, 0], [np.pi / 2] * 2])
    action[2] = 0.05  # lift the mounted wrist by 5 cm
    start = data.xpos[scene.palm_body_id].copy()
    scene.set_action(data, action)
    for _ in range(500):
        mujoco.mj_step(model, data)
    np.testing.assert_allclose(data.xpos[scene.palm_body_id] - start, [0, 0, 0.05], atol=2e-3)


def _fingers_with(index: int, **changes) -> list[dict]:
    raw = yaml.safe_load((HAND_ROOT / "dexforge_right" / "hand.yaml").read_text())
    fingers = raw["fingers"]
    fingers[index] = {k: v for k, v in {**fingers[index], **changes}.items() if v is not None}
    return fingers


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        (
            {"fingers": _fingers_with(1, pad_site=None)},
            "missing required key 'fingers[1].pad_site'",
        ),
        ({"fingers": _fingers_with(0, joints="FFJ4")}, "fingers[0].joints: expected a list"),
        ({"fingers": _fingers_with(0, nail=1)}, "unknown key 'fingers[0].nail'; valid keys in"),
        ({"side": "middle"}, "side: 'middle' is not valid; valid values: 'right', 'left'"),
        (
            {"pad": {"row_counts": [6, 0]}},
            "pad.row_counts: 0 is out of range; valid range",
        ),
        ({"pad": {"max_shear": 0.0}}, "max_shear must be > 0"),
        ({"mount": {"pos": [0, 0]}}, "mount.pos: expected 3 values, got 2"),
        ({"wrist": {"joints": ["wrist_tx"]}}, "wrist.joints must list 6 joints"),
        ({"poses": {"open": {"FFJ3": "wide"}}}, "poses.open.FFJ3: expected a number, got 'wide'"),
        ({"poses": {"open": {"XXJ9": 0.1}}}, "poses.open: unknown key(s) ['XXJ9']"),
    ],
)
def test_malformed_spec_entries_are_one_line_errors_naming_the_key(tmp_path, changes, message):
    """The hand.yaml is checked by the config validator (pipeline.schema) before its MJCF."""
    with pytest.raises(HandSpecError) as err:
        load_hand_spec(_spec_copy(tmp_path, **changes))
    assert message in str(err.value) and "hand.yaml" in str(err.value)
    assert "\n" not in str(err.value)


def test_empty_optional_sections_take_their_defaults(tmp_path):
    spec = load_hand_spec(_spec_copy(tmp_path, pad=None, mount=None, wrist=None))
    shipped = load_hand_spec("dexforge_right")
    assert spec.pad == PadSpec() and spec.pad.n_markers == 33
    assert spec.mount_pos == (0.0, 0.0, 0.0) and spec.mount_quat == (1.0, 0.0, 0.0, 0.0)
    assert spec.wrist_joints == () and spec.fingers == shipped.fingers


def test_joint_actuator_mapping_round_trips_for_a_coupled_and_a_direct_hand(tmp_path):
    """Coupled: actuator targets -> joints -> actuators is exact and shares a tendon's target
    evenly; joints -> actuators keeps J1 + J2. Direct: both ways are the identity, bit for bit."""
    (tmp_path / "finger.xml").write_text(TENDON_HAND)
    finger = {"name": "ff", "joints": ["J2", "J1"], "tip_body": "dist", "pad_site": "pad"}
    raw = {"name": "t", "mjcf": "finger.xml", "root_body": "base", "palm_body": "base"}
    raw["thumb"] = "ff"
    raw["fingers"] = [{**finger, "actuators": ["A_J0"]}]
    (tmp_path / "hand.yaml").write_text(yaml.safe_dump(raw))
    coupled = load_hand_spec(tmp_path / "hand.yaml")
    ctrl = np.array([[0.6], [1.9], [0.0]])
    q = coupled.finger_q(ctrl)
    np.testing.assert_allclose(q, [[0.3, 0.3], [0.95, 0.95], [0, 0]])
    np.testing.assert_allclose(coupled.finger_ctrl(q), ctrl)
    np.testing.assert_allclose(coupled.finger_ctrl(np.array([0.1, 0.7])), [0.8])
    direct = load_hand_spec("dexforge_right")
    assert direct.direct and direct.n_action == 28
    assert direct.action_layout()[6:] == direct.finger_joints
    rng = np.random.default_rng(0)
    q = rng.uniform(-1, 1, size=(4, 22))
    assert np.array_equal(direct.finger_ctrl(q), q) and np.array_equal(direct.finger_q(q), q)
    np.testing.assert_array_equal(direct.coupling_matrix(), np.eye(22))


def test_a_joint_no_actuator_drives_is_named(tmp_path):
    (tmp_path / "finger.xml").write_text(TENDON_HAND.replace('<joint joint="J2" coef="1"/>', ""))
    finger = {"name": "ff", "joints": ["J2", "J1"], "tip_body": "dist", "pad_site": "pad"}
    raw = {"name": "t", "mjcf": "finger.xml", "root_body": "base", "palm_body": "base"}
    raw["thumb"] = "ff"
    raw["fingers"] = [{**finger, "actuators": ["A_J0"]}]
    (tmp_path / "hand.yaml").write_text(yaml.safe_dump(raw))
    with pytest.raises(HandSpecError, match=r"fingers: joints \['J2'\] have no actuator"):
        load_hand_spec(tmp_path / "hand.yaml")
