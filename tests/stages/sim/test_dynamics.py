"""Torque features (Pinocchio rnea) against MuJoCo's inverse dynamics (``mj_inverse``).

Like with like: MuJoCo's constraints are disabled (contacts, joint limits, frictionloss: none of
them is a term of the tree), so ``qfrc_inverse = M qacc + bias - qfrc_passive``. With passive
forces off too (damper, spring, gravity compensation) it must equal the features' ``inverse``;
with them on (as the stages simulate: dexforge's hand is gravity-compensated, the Menagerie
hand damped) their ``actuation``. A palm-based model (the fingers on a fixed mount) must give
the finger rows of the whole hand's inverse dynamics when the wrist stands still in a random
orientation (and, on dexforge's hands, accelerates along its slides). Hands: dexforge's right
(own wrist) and left (mounted: six joints on the palm) and the Menagerie Shadow Hand (tendon-
coupled J1/J2, armature, damping, frictionloss; skipped when absent).
"""

import copy

import mujoco
import numpy as np
import pytest

from stages.sim.dynamics import HandDynamics
from stages.sim.hand_spec import load_hand_spec
from stages.sim.scene import build_scene
from tests.stages.shadow_hand import shadow_hand_model

TOL = 1e-9
_OFF = mujoco.mjtDisableBit


def _model(name):
    if name == "menagerie_shadow":
        return shadow_hand_model(), "rh_palm"
    spec = load_hand_spec(name)
    return build_scene(spec, None, goal=False).model, spec.palm_body


def _variant(model, passive: bool):
    model = copy.deepcopy(model)
    model.opt.disableflags |= int(_OFF.mjDSBL_CONSTRAINT)
    if not passive:
        model.opt.disableflags |= int(_OFF.mjDSBL_DAMPER | _OFF.mjDSBL_SPRING)
        model.body_gravcomp[:] = 0.0
    return model


def _random_state(model, rng):
    qpos = model.qpos0.copy()
    for j in range(model.njnt):
        lo, hi = model.jnt_range[j] if model.jnt_limited[j] else (-np.pi, np.pi)
        qpos[model.jnt_qposadr[j]] = rng.uniform(max(lo, -np.pi), min(hi, np.pi))
    return qpos, rng.normal(0.0, 2.0, model.nv), rng.normal(0.0, 20.0, model.nv)


def _inverse(model, qpos, qvel, qacc):
    data = mujoco.MjData(model)
    data.qpos[:], data.qvel[:], data.qacc[:] = qpos, qvel, qacc
    mujoco.mj_inverse(model, data)
    return data


HANDS = ["dexforge_right", "dexforge_left", "menagerie_shadow"]


@pytest.mark.parametrize("passive", [False, True], ids=["tree_only", "as_simulated"])
@pytest.mark.parametrize("hand", HANDS)
def test_world_based_matches_mj_inverse(hand, passive):
    model = _variant(_model(hand)[0], passive)
    dyn = HandDynamics(model)
    assert dyn.nv == model.nv and list(dyn.dofs) == list(range(model.nv))
    rng = np.random.default_rng(7)
    worst, largest, passive_size = 0.0, 0.0, 0.0
    for _ in range(6):
        qpos, qvel, qacc = _random_state(model, rng)
        data = _inverse(model, qpos, qvel, qacc)
        f = dyn.features(*dyn.state_of(data)[:3])
        got = f.actuation if passive else f.inverse
        worst = max(worst, np.abs(got[0] - data.qfrc_inverse).max())
        largest = max(largest, np.abs(data.qfrc_inverse).max())
        passive_size = max(passive_size, np.abs(f.passive).max())
        still = _inverse(model, qpos, np.zeros(model.nv), np.zeros(model.nv))
        f0 = dyn.features(qpos[None], np.zeros((1, model.nv)), np.zeros((1, model.nv)))
        expected = still.qfrc_inverse + (f0.passive[0] if passive else 0.0)  # g(q)
        np.testing.assert_allclose(f0.gravity[0], expected, rtol=0, atol=TOL)
    assert worst < TOL, worst
    assert largest > 0.1  # torques of real size were compared
    assert (passive_size > 1e-3) == passive  # the passive terms were exercised (or truly off)


@pytest.mark.parametrize("hand", HANDS)
def test_palm_based_fingers_match_the_whole_hand(hand):
    whole, palm = _model(hand)
    model = _variant(whole, passive=True)
    dyn = HandDynamics(model, palm)
    palm_id = model.body(palm).id
    assert all(model.jnt_bodyid[model.dof_jntid[d]] != palm_id for d in dyn.dofs)
    wrist = np.setdiff1d(np.arange(model.nv), dyn.dofs)
    slides = [d for d in wrist if model.jnt_type[model.dof_jntid[d]] == mujoco.mjtJoint.mjJNT_SLIDE]
    rng = np.random.default_rng(11)
    for _ in range(6):
        qpos, qvel, qacc = _random_state(model, rng)
        qvel[wrist], qacc[wrist] = 0.0, 0.0  # the mount stands still ...
        qacc[slides] = rng.normal(0.0, 3.0, len(slides))  # ... or only translates
        data = _inverse(model, qpos, qvel, qacc)
        mount_acc = data.xaxis[model.dof_jntid[slides]].T @ qacc[slides]
        q, qd, qdd, rot = dyn.state_of(data)
        f = dyn.features(q, qd, qdd, mount_rot=rot, mount_acc=mount_acc)
        np.testing.assert_allclose(f.actuation[0], data.qfrc_inverse[dyn.dofs], rtol=0, atol=TOL)
        upright = dyn.features(q, qd, qdd, mount_rot=np.eye(3), mount_acc=mount_acc)
        assert np.abs(upright.actuation[0] - f.actuation[0]).max() > 1e-4  # orientation counts


def test_bad_inputs_are_one_line_errors():
    model, palm = _model("dexforge_right")
    with pytest.raises(ValueError, match=r"no body 'nope' in the model; valid: \["):
        HandDynamics(model, "nope")
    dyn = HandDynamics(model, palm)
    zeros = np.zeros((2, dyn.nv))
    with pytest.raises(ValueError, match="needs mount_rot"):
        dyn.features(zeros, zeros, zeros)
    with pytest.raises(ValueError, match=rf"qd must have shape \(B, {dyn.nv}\)"):
        dyn.features(zeros, zeros[:, :-1], zeros, mount_rot=np.eye(3))
