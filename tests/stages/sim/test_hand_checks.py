"""Tests of the hand spec's role, count and placement checks (stages.sim.hand_spec, scene)."""

from pathlib import Path

import mujoco
import numpy as np
import pytest
import yaml

from stages.contacts.table import read_contacts, to_numpy, write_contacts
from stages.release.masks import all_masks
from stages.sim.hand_spec import HAND_ROOT, HandSpecError, load_hand_spec
from stages.sim.scene import SceneError, build_scene


def _spec(tmp_path: Path, name: str = "dexforge_left", **changes) -> Path:
    raw = yaml.safe_load((HAND_ROOT / name / "hand.yaml").read_text())
    raw["mjcf"] = str(HAND_ROOT / name / raw["mjcf"])
    raw.update(changes)
    path = tmp_path / "hand.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


def _fingers(name: str = "dexforge_left") -> list[dict]:
    return yaml.safe_load((HAND_ROOT / name / "hand.yaml").read_text())["fingers"]


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"thumb": "thumb"}, "thumb: 'thumb' is not a finger; fingers: ['ff', 'mf'"),
        ({"fingers": _fingers()[:2] + _fingers()}, "fingers: a hand needs 1 to 6 fingers"),
        ({"seeds": {"can": {"height": [0.5]}}}, "seeds.can.height: one value per finger"),
    ],
)
def test_finger_roles_and_count_are_one_line_errors_naming_the_key(tmp_path, changes, message):
    with pytest.raises(HandSpecError) as err:
        load_hand_spec(_spec(tmp_path, **changes))
    assert message in str(err.value) and "\n" not in str(err.value)


def test_the_thumb_is_named_not_positional(tmp_path):
    fingers = _fingers()
    fingers[-1]["name"] = "pollex"
    spec = load_hand_spec(_spec(tmp_path, fingers=fingers, thumb="pollex"))
    assert spec.thumb == "pollex" and spec.thumb_index == 4
    first = load_hand_spec(_spec(tmp_path, fingers=_fingers()[4:] + _fingers()[:4]))
    assert first.finger_names[0] == "th" and first.thumb_index == 0  # any place in the list
    assert load_hand_spec("dexforge_right").thumb == "th"


def test_a_four_finger_hand_loads_simulates_and_writes_contacts(tmp_path):
    """A hand without a little finger: 16 masks, a 4-finger contacts table (the 5-finger schema
    used to reject it with an empty 'Column' error)."""
    raw = yaml.safe_load((HAND_ROOT / "dexforge_left" / "hand.yaml").read_text())
    fingers = [f for f in raw["fingers"] if f["name"] != "lf"]
    poses = {
        k: {j: v for j, v in p.items() if not j.startswith("LF")} for k, p in raw["poses"].items()
    }
    spec = load_hand_spec(_spec(tmp_path, fingers=fingers, poses=poses))
    assert spec.finger_names == ("ff", "mf", "rf", "th") and spec.n_action == 6 + 17
    assert all_masks(len(spec.fingers)).shape == (16, 4)
    scene = build_scene(spec, None)
    data = mujoco.MjData(scene.model)
    scene.reset(data, q=spec.pose_vector("neutral"))
    for _ in range(50):
        mujoco.mj_step(scene.model, data)
    assert np.all(np.isfinite(data.qpos))
    n, f, j = 3, len(spec.fingers), len(spec.finger_joints)
    rows = {
        "config_id": np.arange(n),
        "object_id": np.array(["cube"] * n, dtype=object),
        "mode": np.array(["push"] * n, dtype=object),
        "hand_q": np.zeros((n, spec.n_action)),
        "finger_q": np.zeros((n, j)),
        "object_pose": np.zeros((n, 7)),
        "in_contact": np.ones((n, f), bool),
        "contact_point_obj": np.zeros((n, f, 3)),
        "contact_normal_obj": np.zeros((n, f, 3)),
        "surface_distance": np.zeros((n, f)),
        "pad_uv": np.zeros((n, f, 2)),
        "residual": np.zeros(n),
        "iterations": np.zeros(n, np.int32),
        "max_depth": np.zeros(n),
        "closure_quality": np.zeros(n),
    }
    meta = {"n_action": spec.n_action, "n_joints": j, "fingers": list(spec.finger_names)}
    (tmp_path / "shard").mkdir()
    assert write_contacts(tmp_path / "shard", rows, meta) == n
    table = read_contacts([tmp_path / "shard"])
    assert to_numpy(table, "in_contact").shape == (n, f)


def test_mount_pos_is_in_the_mounted_wrist_frame(tmp_path):
    """Wrist frame z is the way the fingers point (world +x at zero action): 3 cm along it
    moves the palm 3 cm along world x, not up."""
    base = build_scene(load_hand_spec("dexforge_left"), None)
    moved = build_scene(load_hand_spec(_spec(tmp_path, mount={"pos": [0, 0, 0.03]})), None)
    d0, d1 = mujoco.MjData(base.model), mujoco.MjData(moved.model)
    base.reset(d0)
    moved.reset(d1)
    shift = d1.xpos[moved.palm_body_id] - d0.xpos[base.palm_body_id]
    np.testing.assert_allclose(shift, [0.03, 0, 0], atol=1e-9)


def test_a_hand_that_touches_the_table_at_reset_is_an_error(tmp_path):
    """A mount 14 cm along the wrist frame's -y (world down) puts the palm into the table."""
    spec = load_hand_spec(_spec(tmp_path, mount={"pos": [0, -0.14, 0]}))
    with pytest.raises(SceneError) as err:
        build_scene(spec, None)
    msg = str(err.value)
    assert "touches something at reset" in msg and "'table'" in msg and "mount.pos" in msg
    assert "\n" not in msg


def test_mount_body_at_the_root_changes_nothing_and_bad_bodies_are_one_line_errors(tmp_path):
    """mount.body naming root_body is the plain mount; a body that does not carry the palm and
    fingertips, or that the MJCF lacks, is an error naming mount.body."""
    base = load_hand_spec("dexforge_left")
    same = load_hand_spec(_spec(tmp_path, mount={"body": base.root_body}))
    assert same.mount_strip == () and same.mount_pos == base.mount_pos
    assert same.mount_quat == pytest.approx(base.mount_quat)
    tip = base.fingers[0].tip_body
    for body, message in ((tip, f"must carry {base.palm_body!r}"), ("nope", "MJCF lacks")):
        with pytest.raises(HandSpecError) as err:
            load_hand_spec(_spec(tmp_path, mount={"body": body}))
        assert "mount.body" in str(err.value) and message in str(err.value)
        assert "\n" not in str(err.value)
