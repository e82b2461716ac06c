"""Pinocchio kinematics of an IK problem against the NumPy kinematics and MuJoCo itself.

Every problem is checked on random configurations: tip points (``site_xpos``, body points),
joint axes and anchors (``xaxis``/``xanchor``) and position Jacobians (``mj_jac`` at the
point), from Pinocchio (its ``data.J`` path and its frame API), from the NumPy pass the batched
solver uses, and from ``mj_kinematics``; they must agree to 1e-9. The hands: the test hand
(anchor offsets, a joint ``ref``, slides, a free-floating object), dexforge's two hands (the
right one with its own wrist, the left one mounted by the scene builder: six joints on one
body) and the Menagerie Shadow Hand (skipped when it is absent).
"""

import mujoco
import numpy as np
import pytest

from stages.ik import IKProblem, IKProblemError, TipTarget
from stages.ik import kinematics as numpy_kin
from stages.ik import pin_kinematics as pin_kin
from stages.sim.hand_spec import load_hand_spec
from stages.sim.scene import build_scene
from tests.stages.ik.hand_model import FINGER_TIPS, hand_joint_names
from tests.stages.shadow_hand import shadow_hand_model

TOL = 1e-9
_HINGE_SLIDE = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))


def _hinge_slide_joints(model):
    return [j for j in range(model.njnt) if int(model.jnt_type[j]) in _HINGE_SLIDE]


def _problem(model, joints, targets, fixed=None):
    return IKProblem(
        model=model,
        qpos_indices=sorted(model.jnt_qposadr[joints]),
        targets=tuple(targets),
        fixed_qpos=fixed,
    )


def _test_hand_mixed(model):
    """Sites, offset site and body points; one finger joint and the object held elsewhere."""
    joints = [model.joint(n).id for n in hand_joint_names(model) if n != "mf_j2"]
    fixed = model.qpos0.copy()
    fixed[model.joint("mf_j2").qposadr[0]] = 0.7
    fixed[0:7] = [0.2, -0.1, 0.4, 0.6, 0.0, 0.8, 0.0]
    targets = [TipTarget("site", model.site(n).id) for n in FINGER_TIPS] + [
        TipTarget("site", model.site("ff_tip").id, np.array([0.003, -0.002, 0.004])),
        TipTarget("body", model.body("mf3").id, np.array([0.001, 0.002, 0.02])),
        TipTarget("body", model.body("palm").id),
    ]
    return _problem(model, joints, targets, fixed)


def _test_hand_object(model):
    """A point on the free-floating object (a fixed FreeFlyer joint, unnormalised quaternion)."""
    fixed = model.qpos0.copy()
    fixed[0:7] = [0.2, -0.1, 0.4, 0.6, 0.0, 0.8, 0.3]
    targets = (
        TipTarget("site", model.site("th_tip").id),
        TipTarget("body", model.body("object").id, np.array([0.01, 0.02, 0.03])),
    )
    return _problem(model, [model.joint(n).id for n in hand_joint_names(model)], targets, fixed)


def _dexforge(name):
    scene = build_scene(load_hand_spec(name), None, goal=False)
    model = scene.model
    targets = []
    for site in scene.pad_site_ids:
        targets.append(TipTarget("site", int(site)))
        targets.append(TipTarget("site", int(site), np.array([0.0, 0.0, -0.01])))  # align point
    return _problem(model, _hinge_slide_joints(model), targets)


def _shadow():
    model = shadow_hand_model()
    distal = [f"rh_{f}distal" for f in ("ff", "mf", "rf", "lf", "th")]
    targets = [TipTarget("body", model.body(b).id, np.array([0.0, -0.004, 0.02])) for b in distal]
    targets.append(TipTarget("site", model.site("grasp_site").id))
    return _problem(model, _hinge_slide_joints(model), targets)


def _random_q(problem, rng, batch):
    lower = np.maximum(problem.lower, -np.pi)
    upper = np.minimum(problem.upper, np.pi)
    return rng.uniform(lower, upper, size=(batch, problem.n_dof))


def _mujoco(problem, q):
    """Points, axes, anchors and point Jacobians from mj_kinematics / mj_jac, row by row."""
    model = problem.model
    data = mujoco.MjData(model)
    out = {k: [] for k in ("points", "axes", "anchors", "jac")}
    jacp = np.zeros((3, model.nv))
    for row in q:
        data.qpos[:] = problem.full_qpos(row)
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        points, jacs = [], []
        for t in problem.targets:
            if t.kind == "site":
                pos, mat, body = data.site_xpos[t.id], data.site_xmat[t.id], model.site_bodyid[t.id]
            else:
                pos, mat, body = data.xpos[t.id], data.xmat[t.id], t.id
            point = pos + mat.reshape(3, 3) @ t.local_offset
            mujoco.mj_jac(model, data, jacp, None, point, int(body))
            points.append(point)
            jacs.append(jacp[:, problem.dof_indices].copy())
        out["points"].append(points)
        out["jac"].append(jacs)
        out["axes"].append(data.xaxis[problem.joint_ids])
        out["anchors"].append(data.xanchor[problem.joint_ids])
    return {k: np.array(v) for k, v in out.items()}


BUILDERS = {
    "test_hand_mixed": lambda model: _test_hand_mixed(model),
    "test_hand_object": lambda model: _test_hand_object(model),
    "dexforge_right": lambda model: _dexforge("dexforge_right"),
    "dexforge_left": lambda model: _dexforge("dexforge_left"),
    "menagerie_shadow": lambda model: _shadow(),
}


@pytest.mark.parametrize("name", list(BUILDERS))
def test_pin_numpy_and_mujoco_agree(name, model):
    problem = BUILDERS[name](model)
    q = _random_q(problem, np.random.default_rng(len(name)), 12)
    ref = _mujoco(problem, q)
    pin_fk = pin_kin.forward_kinematics(problem, q)
    np_fk = numpy_kin.forward_kinematics(problem, q)
    fast = pin_kin.points_and_jacobians(problem, q)
    on_path = pin_kin.pin_kinematics(problem).ancestor.any(axis=0)  # NumPy: zero rows elsewhere
    for field in ("points", "axes", "anchors"):
        np.testing.assert_allclose(getattr(pin_fk, field), ref[field], rtol=0, atol=TOL)
        cols = slice(None) if field == "points" else on_path
        np.testing.assert_allclose(getattr(np_fk, field)[:, cols], ref[field][:, cols], atol=TOL)
    np.testing.assert_allclose(fast.points, ref["points"], rtol=0, atol=TOL)
    for jac in (
        fast.jac,
        pin_kin.frame_jacobians(problem, q),
        numpy_kin.jacobians_from(problem, pin_fk),
        numpy_kin.jacobians_from(problem, np_fk),
    ):
        assert jac.shape == (len(q), problem.n_targets, 3, problem.n_dof)
        np.testing.assert_allclose(jac, ref["jac"], rtol=0, atol=TOL)
    assert np.abs(ref["jac"]).max() > 0.05  # the comparison is not between zeros


def test_rows_are_independent_of_their_batch(model):
    problem = _test_hand_mixed(model)
    q = _random_q(problem, np.random.default_rng(3), 5)
    whole = pin_kin.points_and_jacobians(problem, q)
    for b in range(len(q)):
        alone = pin_kin.points_and_jacobians(problem, q[b : b + 1])
        assert np.array_equal(alone.points[0], whole.points[b])
        assert np.array_equal(alone.jac[0], whole.jac[b])


def test_model_is_cached_per_problem_and_checks_q(model):
    problem = _test_hand_mixed(model)
    assert pin_kin.pin_kinematics(problem) is pin_kin.pin_kinematics(problem)
    q = problem.fixed_qpos[None, problem.qpos_indices]
    np.testing.assert_allclose(
        pin_kin.forward_points(problem, q), numpy_kin.forward_points(problem, q), atol=TOL
    )
    with pytest.raises(IKProblemError, match=r"q must have shape \(B, "):
        pin_kin.point_jacobians(problem, np.zeros(problem.n_dof))
