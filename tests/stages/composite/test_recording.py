"""Composite MCAP samples: finger links coloured by owner, ownership and commands per step."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from stages.composite.recording import (
    COLOURS,
    OwnershipRecorder,
    finger_link_owners,
    ownership_model,
)
from stages.release.masks import expand_mask, parse_mask
from stages.sim.hand_spec import load_hand_spec
from tests.stages.sim.mcap.checks import check_episode, read_messages


@pytest.fixture(scope="module")
def hand():
    spec = load_hand_spec("dexforge_right")
    return spec, mujoco.MjModel.from_xml_path(str(spec.mjcf))


def _fingers(spec):
    return {f.name: f.joints for f in spec.fingers}


def test_links_take_their_owners_colour(hand):
    spec, model = hand
    owners = finger_link_owners(model, _fingers(spec), "00111")  # rf, lf, th hold
    name = {b: mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in owners}
    by = {n: owners[b] for b, n in name.items()}
    assert by["ffdistal"] == "task_b" and by["mfproximal"] == "task_b"
    assert by["rfdistal"] == "task_a" and by["thdistal"] == "task_a"
    palm = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, spec.palm_body)
    assert palm not in owners
    coloured = ownership_model(model, owners)
    for g in range(model.ngeom):
        side = owners.get(int(model.geom_bodyid[g]))
        if side:
            assert tuple(coloured.geom_rgba[g]) == pytest.approx(COLOURS[side])
    assert model.geom_rgba is not coloured.geom_rgba  # the scene's model is untouched


def test_recording_holds_ownership_per_phase(hand, tmp_path):
    spec, model = hand
    data = mujoco.MjData(model)
    masks = expand_mask(spec, parse_mask("00111"))
    layout = spec.action_layout()
    n = len(layout)
    path = tmp_path / "rollout.mcap"
    with OwnershipRecorder(
        path, model, _fingers(spec), "00111", layout, {"pair": "GraspBall/OpenDoor"}, 0.02
    ) as rec:
        everything = np.ones(n, dtype=bool)
        for _ in range(2):
            mujoco.mj_step(model, data)
            rec(data, "init", everything, ~everything, np.zeros(n), None)
        for _ in range(3):
            mujoco.mj_step(model, data)
            rec(data, "concurrent", masks.task_a, masks.task_b, np.ones(n), 2 * np.ones(n))
        rec.update_metadata({"success": "True"})
    check_episode(path, require_topics=["/ownership", "/ownership/joints", "/action/task_a"])
    msgs = read_messages(path)
    own = [m for t, _, m in msgs if t == "/ownership"]
    assert [o["phase"] for o in own] == ["init", "concurrent"]
    assert own[1]["task_b_fingers"] == "ff mf"
    assert "wrist_tx" in own[1]["task_b_actions"].split()
    assert "wrist_tx" not in own[1]["task_a_actions"].split()
    joints = [m for t, _, m in msgs if t == "/ownership/joints"]
    assert joints[0]["FFJ3"] == 1 and joints[-1]["FFJ3"] == 2 and joints[-1]["THJ1"] == 1
    cmd_b = [m for t, _, m in msgs if t == "/action/task_b"][-1]
    assert cmd_b["FFJ3"] == 2.0 and cmd_b["THJ1"] is None  # Task B never shown on A's joints
