"""Exact restore, fingerprints and library storage of held states."""

import mujoco
import numpy as np
import pytest

from stages.contacts.config import SceneConfig, SimConfig
from stages.held.fingers import FingerMap
from stages.held.scene import fresh_scene, skill_scene
from stages.held.skills import SKILLS
from stages.held.states import (
    ARRAY_FIELDS,
    STATE_SPEC,
    FingerprintMismatch,
    HeldStateLibrary,
    LibraryError,
    capture_state,
    load_library,
    model_fingerprint,
    restore_state,
    save_library,
)
from stages.held_states.config import GraspPhases
from stages.held_states.simulate import execute_grasp


def _rollout(model, data, steps):
    out = []
    for _ in range(steps):
        mujoco.mj_step(model, data)
        out.append(np.concatenate([data.qpos, data.qvel, data.actuator_force]))
    return np.array(out)


@pytest.fixture(scope="module")
def held(decomposed, scene_cfg, grasps):
    xml = str(decomposed[1]["ball"] / "object.xml")
    scene = skill_scene(scene_cfg, xml)
    data = mujoco.MjData(scene.model)
    out = execute_grasp(
        scene, data, grasps["ball"].hand_q[0], SKILLS["GraspBall"], GraspPhases(), FingerMap(scene)
    )
    assert out.ok, out.reason
    return xml, scene, data


def test_restored_state_reproduces_the_original_rollout_bit_for_bit(held, scene_cfg):
    xml, scene, data = held
    state = capture_state(scene.model, data)
    fingerprint = model_fingerprint(scene.model)
    original = _rollout(scene.model, data, 150)  # the original run goes on from the state
    fresh = fresh_scene(scene_cfg, xml)
    assert fresh.model is not scene.model
    replay = mujoco.MjData(fresh.model)
    restore_state(fresh.model, replay, state, fingerprint)
    again = _rollout(fresh.model, replay, 150)
    assert np.array_equal(original, again)
    # the rollout moves: the test is not comparing two frozen states
    assert np.abs(original[-1] - original[0]).max() > 0


def test_state_holds_ctrl_and_warmstart(held):
    _, scene, data = held
    assert (
        mujoco.mj_stateSize(scene.model, STATE_SPEC)
        > scene.model.nq + scene.model.nv + scene.model.nu
    )


def test_two_builds_share_a_fingerprint_and_other_models_are_refused(held, scene_cfg, decomposed):
    xml, scene, data = held
    state = capture_state(scene.model, data)
    fingerprint = model_fingerprint(scene.model)
    assert model_fingerprint(fresh_scene(scene_cfg, xml).model) == fingerprint
    other_dt = SceneConfig(sim=SimConfig(timestep=0.001))
    for other in (
        fresh_scene(other_dt, xml),  # same size state, other physics
        fresh_scene(scene_cfg, str(decomposed[1]["mug"] / "object.xml")),
    ):
        assert model_fingerprint(other.model) != fingerprint
        with pytest.raises(FingerprintMismatch, match="belongs to model"):
            restore_state(other.model, mujoco.MjData(other.model), state, fingerprint)


def test_library_roundtrip_and_empty_library_error(tmp_path, held):
    _, scene, data = held
    state = capture_state(scene.model, data)
    lib = HeldStateLibrary(
        "GraspBall",
        "ball",
        model_fingerprint(scene.model),
        state=state[None],
        reference=np.zeros((1, 28)),
        finger_q=np.zeros((1, 22)),
        object_pose=np.zeros((1, 7)),
        in_contact=np.ones((1, 5), bool),
        finger_force=np.ones((1, 5)),
        translation=np.zeros((1, 6)),
        rotation=np.zeros((1, 6)),
        config_id=np.array([7]),
    )
    save_library(tmp_path / "a.npz", lib)
    back = load_library(tmp_path / "a.npz")
    assert back.fingerprint == lib.fingerprint and np.array_equal(back.state, lib.state)
    empty = lib._replace(**{k: getattr(lib, k)[:0] for k in ARRAY_FIELDS})
    save_library(tmp_path / "e.npz", empty)
    with pytest.raises(LibraryError, match="is empty"):
        load_library(tmp_path / "e.npz")
    with pytest.raises(LibraryError, match="does not exist"):
        load_library(tmp_path / "missing.npz")
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(LibraryError, match="malformed"):
        load_library(tmp_path / "bad.npz")
    with pytest.raises(LibraryError, match="shape"):
        restore_state(scene.model, mujoco.MjData(scene.model), state[:-1])
