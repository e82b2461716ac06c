"""The composite scene: exact restore of held states, fixture parked and placed."""

import mujoco
import numpy as np
import pytest

from stages.compose.scene import (
    PARKED,
    TOUCH_FIXTURE,
    TOUCH_TABLE,
    fixture_of,
    touch_label,
)
from stages.held.states import FingerprintMismatch, restore_state
from stages.primitives.skill import SkillError
from tests.stages.compose.cenv_fixtures import compose_inputs, world  # noqa: F401

pytestmark = pytest.mark.slow  # builds a decompose artifact and held states (~10 s)


def test_restore_is_exact_and_steps_reproduce_the_skill_scene(world):  # noqa: F811
    cs, lib = world.scene, world.library
    skill = cs.skill_scene.model
    for k in range(lib.size):
        ref = mujoco.MjData(skill)
        restore_state(skill, ref, lib.state[k], lib.fingerprint)
        model = cs.model_copy()
        data = mujoco.MjData(model)
        cs.restore_held(model, data, lib.state[k], lib.fingerprint)
        qs, qd = cs._q
        vs, vd = cs._v
        # bit for bit: the hand and object state equals the stored one
        assert np.array_equal(data.qpos[qd], ref.qpos[qs])
        assert np.array_equal(data.qvel[vd], ref.qvel[vs])
        assert np.array_equal(data.ctrl[cs._u[1]], ref.ctrl)
        assert np.array_equal(data.qacc_warmstart[vd], ref.qacc_warmstart[vs])
        assert data.qpos[cs.fixture_qadr] == cs.fixture.reset_q
        assert np.allclose(model.body_pos[cs.fixture_root], PARKED)
        # k steps in the composite scene (fixture parked) are the skill scene's steps
        for _ in range(100):
            mujoco.mj_step(skill, ref)
            mujoco.mj_step(model, data)
        assert np.array_equal(data.qpos[qd], ref.qpos[qs])
        assert np.array_equal(data.qvel[vd], ref.qvel[vs])
        assert not cs.fixture_touches(data)


def test_restore_refuses_another_models_state(world):  # noqa: F811
    cs, lib = world.scene, world.library
    model = cs.model_copy()
    with pytest.raises(FingerprintMismatch):
        cs.restore_held(model, mujoco.MjData(model), lib.state[0], "0" * 64)


def test_place_and_park_move_only_this_environments_fixture(world):  # noqa: F811
    cs = world.scene
    m1, m2 = cs.model_copy(), cs.model_copy()
    d1 = mujoco.MjData(m1)
    mujoco.mj_forward(m1, d1)
    cs.place_fixture(m1, d1, (0.05, -0.02, 0.3))
    assert np.allclose(m1.body_pos[cs.fixture_root], (0.05, -0.02, cs.table.height))
    assert np.allclose(m2.body_pos[cs.fixture_root], PARKED)  # the other copy is untouched
    assert np.allclose(d1.xquat[cs.fixture_root], (np.cos(0.15), 0, 0, np.sin(0.15)))
    cs.park_fixture(m1, d1)
    assert np.allclose(d1.xpos[cs.fixture_root], PARKED)


def test_unknown_task_b_is_a_one_line_error():
    with pytest.raises(SkillError, match="unknown Task-B skill 'OpenWindow'; valid: OpenDoor"):
        fixture_of("OpenWindow")


def _touches_by_name(model, data, object_body: int) -> int:
    """The oracle: what the object touches, classified by body names."""
    flags = 0
    for c in data.contact[: data.ncon]:
        b1, b2 = model.geom_bodyid[c.geom1], model.geom_bodyid[c.geom2]
        if (b1 == object_body) == (b2 == object_body):
            continue
        other = b2 if b1 == object_body else b1
        root = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, model.body_rootid[other])
        if root.startswith("fixture"):
            flags |= TOUCH_FIXTURE
        elif other == 0:
            flags |= TOUCH_TABLE
    return flags


def test_object_touches_tells_fixture_and_table_apart_and_ignores_the_hand(world):  # noqa: F811
    cs, lib = world.scene, world.library
    s = cs.scene
    model = cs.model_copy()
    data = mujoco.MjData(model)
    adr = s.object_qpos_adr
    seen = set()
    # a held state (the hand touches the object; the fixture is parked)
    cs.restore_held(model, data, lib.state[0], lib.fingerprint)
    assert data.ncon > 0
    assert cs.object_touches(data) == _touches_by_name(model, data, s.object_body_id)
    assert not cs.object_touches(data) & TOUCH_FIXTURE
    seen.add(cs.object_touches(data))
    # the object sunk 5 mm into the table from its reset pose (resting on it), the hand away
    mujoco.mj_resetData(model, data)
    data.qpos[s.wrist_qpos_adr[2]] = 0.3  # the hand up and out of the way
    data.qpos[adr + 2] -= 0.005
    mujoco.mj_forward(model, data)
    on_table = cs.object_touches(data)
    assert on_table == _touches_by_name(model, data, s.object_body_id)
    seen.add(on_table)
    # the fixture stood where the object is: both
    cs.place_fixture(model, data, (0.0, 0.0, 0.0))
    both = cs.object_touches(data)
    assert both == _touches_by_name(model, data, s.object_body_id)
    seen.add(both)
    # lifted into the air with the fixture parked: nothing
    cs.park_fixture(model, data, forward=False)
    data.qpos[adr + 2] = cs.table.height + 0.3
    mujoco.mj_forward(model, data)
    assert cs.object_touches(data) == 0
    assert seen >= {TOUCH_TABLE, TOUCH_FIXTURE | TOUCH_TABLE}
    assert [touch_label(f) for f in range(4)] == ["", "fixture", "table", "fixture+table"]
