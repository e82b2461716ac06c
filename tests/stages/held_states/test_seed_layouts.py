"""A hand spec's per-finger pad standoff of an IK seed layout (``seeds.<layout>.standoff``,
stages/held_states/seed_layouts.py and seed_grasps.py): the IK puts each pad that far off the
surface; a standoff equal to the stage's default gives the default's grasps exactly."""

import json

import numpy as np
import pytest
import yaml

from stages.contacts.config import SceneConfig
from stages.held.scene import skill_scene
from stages.held_states.seed_grasps import LAYOUTS, hand_layout, seed_grasps, shape_size
from stages.sim.hand_spec import HAND_ROOT, load_hand_spec
from stages.sim.hand_types import HandSpecError
from stages.sim.surface import ObjectSurface


def _hand(folder, seeds: dict):
    base = HAND_ROOT / "dexforge_right"
    raw = yaml.safe_load((base / "hand.yaml").read_text())
    raw["mjcf"] = str(base / raw["mjcf"])
    raw["seeds"] = seeds
    path = folder / f"standoff_{len(list(folder.glob('standoff_*')))}.yaml"  # scenes are cached
    path.write_text(yaml.safe_dump(raw))
    return path


def test_a_spec_sets_the_pad_standoff_of_a_layout_per_finger(tmp_path):
    spec = load_hand_spec(
        _hand(tmp_path, {"stick_pinch": {"standoff": [0.001, 0.002, 0, 0, 0.003]}})
    )
    pinch = hand_layout(LAYOUTS["stick_pinch"], spec, "stick_pinch")
    assert pinch.standoff == (0.001, 0.002, 0.0, 0.0, 0.003)
    assert hand_layout(LAYOUTS["can"], spec, "can").standoff == ()  # other layouts: default
    with pytest.raises(HandSpecError, match=r"seeds.stick_pinch.standoff: one value per finger"):
        load_hand_spec(_hand(tmp_path, {"stick_pinch": {"standoff": [0.002, 0.002]}}))


def _stick_grasps(path, decomposed, count=6):
    stick = decomposed[1]["stick"]
    scene = skill_scene(SceneConfig(hand=str(path)), str(stick / "object.xml"))
    size = shape_size("lying_cylinder", json.loads((stick / "props.json").read_text())["extents"])
    g = seed_grasps(
        scene,
        "lying_cylinder",
        size,
        count,
        np.random.default_rng(7),
        standoff=0.006,
        layout=LAYOUTS["stick_pinch"],
        layout_name="stick_pinch",
    )
    return scene, g, ObjectSurface(str(stick / "object.xml"))


def _gaps(scene, g, surface) -> np.ndarray:
    """Pad-surface distances of the grasps [m].  # (B, F)"""
    import mujoco

    m, d = scene.model, mujoco.MjData(scene.model)
    rest = scene.object_rest_pose
    out = []
    for hand in g.hand_q:
        d.qpos[scene.wrist_qpos_adr], d.qpos[scene.finger_qpos_adr] = hand[:6], hand[6:]
        mujoco.mj_kinematics(m, d)
        pads = d.site_xpos[scene.pad_site_ids] - rest[:3]
        out.append(surface.nearest(pads, distmax=1.0).distance)
    return np.array(out)


def test_seed_grasps_put_the_pads_at_the_specs_standoff(tmp_path, decomposed):
    """The stick pinch's placed pads (ff, mf, th) end at the spec's 2 mm instead of the stage's
    6 mm (within the IK's ~1 mm); the spec giving 6 mm for every finger reproduces the default
    grasps bit for bit."""
    plain = _stick_grasps(HAND_ROOT / "dexforge_right" / "hand.yaml", decomposed)
    same = _stick_grasps(_hand(tmp_path, {"stick_pinch": {"standoff": [0.006] * 5}}), decomposed)
    np.testing.assert_array_equal(same[1].hand_q, plain[1].hand_q)
    closer = _stick_grasps(_hand(tmp_path, {"stick_pinch": {"standoff": [0.002] * 5}}), decomposed)
    placed = [0, 1, 4]
    far, near = _gaps(*plain)[:, placed], _gaps(*closer)[:, placed]
    assert np.abs(far - 0.006).max() < 0.0015, far
    assert np.abs(near - 0.002).max() < 0.0015, near
