"""Tests of the Task-B fixture assets (assets/fixtures/*), their specs
(stages.primitives.fixtures) and their attachment to the scene (stages.sim.fixture_mjcf and
build_scene's ``fixtures``)."""

import mujoco
import numpy as np
import pytest

from stages.primitives.fixtures import FIXTURE_DIR, FIXTURES, PoseRange, fixture_spec
from stages.primitives.skill import SkillError
from stages.sim.fixture_mjcf import load_fixture_spec
from stages.sim.hand_spec import load_hand_spec
from stages.sim.scene import SceneError, build_scene


def _alone(name):
    model = mujoco.MjModel.from_xml_path(str(FIXTURES[name].mjcf))
    return model, mujoco.MjData(model), model.joint(FIXTURES[name].joint)


def _settle(model, data, seconds):
    mujoco.mj_step(model, data, nstep=int(seconds / model.opt.timestep))


@pytest.mark.parametrize("name", sorted(FIXTURES))
def test_fixture_compiles_and_settles_at_reset_without_warnings(name):
    spec = FIXTURES[name]
    model, data, joint = _alone(name)
    assert (FIXTURE_DIR / name / "README.md").is_file()
    assert model.site(spec.site).id >= 0
    data.qpos[joint.qposadr[0]] = spec.reset_q
    _settle(model, data, 2.0)
    assert [w.number for w in data.warning] == [0] * len(data.warning)
    assert np.abs(data.qvel).max() < 1e-6
    # at rest it stays closed / released / off: no success, no progress
    assert abs(data.qpos[joint.qposadr[0]] - spec.reset_q) < 2e-3
    assert not spec.success(model, data, k=None)
    assert spec.progress(model, data, k=None) < 0.01
    data.qpos[joint.qposadr[0]] = spec.goal
    assert spec.success(model, data, k=None) and spec.progress(model, data, k=None) == 1.0


def test_springs_return_and_detents_hold():
    # door: self-closing from 0.3 rad
    model, data, j = _alone("door")
    data.qpos[j.qposadr[0]] = 0.3
    _settle(model, data, 3.0)
    assert data.qpos[j.qposadr[0]] < 0.01
    # button: springs back up from full travel
    model, data, j = _alone("push_button")
    data.qpos[j.qposadr[0]] = 0.009
    _settle(model, data, 1.0)
    assert data.qpos[j.qposadr[0]] < 1e-3
    # microwave: shut below the detent, kicked open (but short of the goal) past it
    for start, lo, hi in ((0.08, -0.01, 0.01), (0.16, 0.3, FIXTURES["microwave"].goal)):
        model, data, j = _alone("microwave")
        data.qpos[j.qposadr[0]] = start
        _settle(model, data, 3.0)
        assert lo < data.qpos[j.qposadr[0]] < hi, start
    # rocker: bistable, each side goes to its own stop
    for start, end in ((-0.03, -0.26), (0.03, 0.26)):
        model, data, j = _alone("rocker_switch")
        data.qpos[j.qposadr[0]] = start
        _settle(model, data, 1.0)
        assert abs(data.qpos[j.qposadr[0]] - end) < 0.02, start


def test_microwave_detent_takes_a_real_pull():
    model, data, j = _alone("microwave")
    torques = []
    for q in np.linspace(0.0, 0.1, 11):
        data.qpos[j.qposadr[0]] = q
        mujoco.mj_forward(model, data)
        torques.append(data.qfrc_passive[j.dofadr[0]])
    assert max(torques) < 0 and -min(torques) > 0.5  # > 2 N at the 0.24 m pull


def test_unknown_fixture_is_a_one_line_error():
    with pytest.raises(SkillError, match="unknown fixture 'fridge'; valid: door") as err:
        fixture_spec("fridge")
    assert "\n" not in str(err.value)


def test_bad_fixture_files_are_one_line_scene_errors(tmp_path):
    with pytest.raises(SceneError, match="does not exist"):
        load_fixture_spec(tmp_path / "nope.xml")
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body name='lid'><joint/><geom size='.01'/></body>"
                   "</worldbody></mujoco>")  # fmt: skip
    with pytest.raises(SceneError, match="fixed root body 'base'") as err:
        load_fixture_spec(bad)
    assert "\n" not in str(err.value)


def test_scene_attaches_fixtures_under_prefixes_at_their_pose():
    hand = load_hand_spec("dexforge_right")
    door, button = FIXTURES["door"].mjcf, FIXTURES["push_button"].mjcf
    pose = [0.1, 0.05, 0.4, np.cos(0.1), 0, 0, np.sin(0.1)]
    scene = build_scene(hand, None, goal=False, fixtures=[(door, pose), (button, (0.0, -0.2, 0.4))])
    m = scene.model
    assert [m.body(i).name for i in scene.fixture_body_ids] == ["fixture/base", "fixture1/base"]
    assert m.joint("fixture/hinge").id >= 0 and m.joint("fixture1/plunger").id >= 0
    data = mujoco.MjData(m)
    mujoco.mj_forward(m, data)
    np.testing.assert_allclose(data.xpos[scene.fixture_body_ids[0]], pose[:3], atol=1e-12)
    np.testing.assert_allclose(data.xquat[scene.fixture_body_ids[0]], pose[3:], atol=1e-12)
    assert len(build_scene(hand, None, goal=False).fixture_body_ids) == 0
    with pytest.raises(SceneError, match="fixture pose"):
        build_scene(hand, None, goal=False, fixtures=[(door, (0.0, 0.0))])


def test_pose_range_samples_inside_and_reproducibly():
    rng_a, rng_b = np.random.default_rng(3), np.random.default_rng(3)
    r = PoseRange(x=(0.0, 0.1), y=(-0.1, -0.05), yaw=(0.2, 0.3))
    a = np.array([r.sample(rng_a) for _ in range(200)])
    b = np.array([r.sample(rng_b) for _ in range(200)])
    np.testing.assert_array_equal(a, b)
    assert np.all(a.min(0) >= [0.0, -0.1, 0.2]) and np.all(a.max(0) <= [0.1, -0.05, 0.3])
    assert len({tuple(c) for c in r.corners()}) == 8
    with pytest.raises(SkillError, match="pose range x"):
        PoseRange(x=(0.1, 0.0), y=(0, 0), yaw=(0, 0)).check("OpenDoor")


def test_failure_reasons_follow_the_state():
    door, button, micro, rocker = (
        FIXTURES[n] for n in ("door", "push_button", "microwave", "rocker_switch")
    )
    assert [door.failure_at(q) for q in (0.0, 0.3, 0.6)] == ["door_closed", "door_partly_open", ""]
    assert [button.failure_at(q) for q in (0.0, 0.004, 0.0061)] == [
        "not_pressed",
        "not_clicked",
        "",
    ]
    # the microwave counts as latched until the detent is passed, however far it is pulled
    assert [micro.failure_at(q) for q in (0.1, 0.3, 0.7)] == ["latched", "door_partly_open", ""]
    assert [rocker.failure_at(q) for q in (-0.26, -0.01, 0.1, 0.25)] == [
        "switch_off", "switch_off", "switch_between", ""
    ]  # fmt: skip
    assert rocker.progress_at(-0.26) == 0.0 and rocker.progress_at(0.2) == 1.0


BOX = """<mujoco model="box"><worldbody><body name="object"><freejoint name="object_free"/>
<geom name="hull_000" type="box" size="0.03 0.02 0.04" mass="0.2"/></body></worldbody></mujoco>"""


def test_scene_holds_an_object_and_a_fixture_for_composition(tmp_path):
    obj = tmp_path / "object.xml"
    obj.write_text(BOX)
    hand = load_hand_spec("dexforge_right")
    scene = build_scene(
        hand, obj, goal=False, object_xy=(0.0, -0.2),
        fixtures=[(FIXTURES["door"].mjcf, (0.1, 0.1, 0.4))],
    )  # fmt: skip
    m, data = scene.model, mujoco.MjData(scene.model)
    scene.reset(data)
    mujoco.mj_step(m, data, nstep=250)
    assert scene.object_body_id >= 0 and len(scene.fixture_body_ids) == 1
    assert m.body(scene.object_body_id).name == "object/object"
    assert abs(data.qpos[m.joint("fixture/hinge").qposadr[0]]) < 2e-3  # the door stays shut
    assert [w.number for w in data.warning] == [0] * len(data.warning)
