import mujoco
import numpy as np
import pytest

from stages.ik import IKProblem, IKProblemError, TipTarget, forward_points, point_jacobians
from tests.stages.ik.hand_model import FINGER_TIPS, hand_joint_names, random_q


@pytest.fixture(scope="module")
def mixed_problem(model):
    """Sites and offset body points; one finger joint and the object held at non-default values."""
    joints = [n for n in hand_joint_names(model) if n != "mf_j2"]
    qpos_of = {n: int(model.joint(n).qposadr[0]) for n in hand_joint_names(model)}
    fixed = model.qpos0.copy()
    fixed[qpos_of["mf_j2"]] = 0.7
    fixed[0:7] = [0.2, -0.1, 0.4, 0.6, 0.0, 0.8, 0.0]  # object freejoint, not an ancestor
    site = [TipTarget("site", model.site(n).id) for n in FINGER_TIPS]
    extra = [
        TipTarget("site", model.site("ff_tip").id, np.array([0.003, -0.002, 0.004])),
        TipTarget("body", model.body("mf3").id, np.array([0.001, 0.002, 0.02])),
        TipTarget("body", model.body("palm").id),
    ]
    return IKProblem(
        model=model,
        qpos_indices=sorted(model.jnt_qposadr[[model.joint(n).id for n in joints]]),
        targets=tuple(site + extra),
        fixed_qpos=fixed,
    )


@pytest.fixture(scope="module")
def partial_problem(model):
    """A target on the (fixed, free-floating) object beside the hand's: the object shares the
    wrist's tree level without its joints; mf and th are on no target's path."""
    joints = hand_joint_names(model)
    fixed = model.qpos0.copy()
    fixed[0:7] = [0.2, -0.1, 0.4, 0.6, 0.0, 0.8, 0.0]
    fixed[3:7] /= np.linalg.norm(fixed[3:7])
    targets = (
        TipTarget("site", model.site("ff_tip").id),
        TipTarget("body", model.body("object").id, np.array([0.01, 0.02, 0.03])),
        TipTarget("body", model.body("palm").id, np.array([0.0, 0.01, 0.0])),
    )
    return IKProblem(
        model=model,
        qpos_indices=sorted(model.jnt_qposadr[[model.joint(n).id for n in joints]]),
        targets=targets,
        fixed_qpos=fixed,
    )


def _mujoco_points(problem, q):
    model = problem.model
    data = mujoco.MjData(model)
    data.qpos[:] = problem.full_qpos(q)
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    points = []
    for t in problem.targets:
        if t.kind == "site":
            frame_pos, frame_mat = data.site_xpos[t.id], data.site_xmat[t.id]
        else:
            frame_pos, frame_mat = data.xpos[t.id], data.xmat[t.id]
        points.append(frame_pos + frame_mat.reshape(3, 3) @ t.local_offset)
    return data, np.array(points)


def _body_of(problem, target):
    return problem.model.site_bodyid[target.id] if target.kind == "site" else target.id


@pytest.mark.parametrize("which", ["mixed_problem", "partial_problem"])
def test_forward_points_match_mj_kinematics(which, request):
    mixed_problem = request.getfixturevalue(which)
    q = random_q(mixed_problem, np.random.default_rng(0), 16)
    q[:, 3:6] = np.random.default_rng(1).uniform(-3.0, 3.0, size=(16, 3))  # full wrist range
    points = forward_points(mixed_problem, q)
    assert points.shape == (16, mixed_problem.n_targets, 3)
    for b in range(len(q)):
        _, expected = _mujoco_points(mixed_problem, q[b])
        np.testing.assert_allclose(points[b], expected, atol=1e-9, rtol=0)


@pytest.mark.parametrize("which", ["mixed_problem", "partial_problem"])
def test_point_jacobians_match_mj_jac(which, request):
    mixed_problem = request.getfixturevalue(which)
    q = random_q(mixed_problem, np.random.default_rng(2), 8)
    jac = point_jacobians(mixed_problem, q)
    nv = mixed_problem.model.nv
    for b in range(len(q)):
        data, points = _mujoco_points(mixed_problem, q[b])
        for t, target in enumerate(mixed_problem.targets):
            jacp = np.zeros((3, nv))
            mujoco.mj_jac(
                mixed_problem.model, data, jacp, None, points[t], _body_of(mixed_problem, target)
            )
            np.testing.assert_allclose(
                jac[b, t], jacp[:, mixed_problem.dof_indices], atol=1e-9, rtol=0
            )


def test_point_jacobians_match_finite_differences(mixed_problem):
    q = random_q(mixed_problem, np.random.default_rng(3), 4)
    jac = point_jacobians(mixed_problem, q)
    eps = 1e-6
    for d in range(mixed_problem.n_dof):
        step = np.zeros(mixed_problem.n_dof)
        step[d] = eps
        fd = (forward_points(mixed_problem, q + step) - forward_points(mixed_problem, q - step)) / (
            2 * eps
        )
        np.testing.assert_allclose(jac[..., d], fd, atol=1e-8, rtol=0)
    # the palm does not move with any finger joint, the mf tip not with ff joints
    ff_cols = [
        i
        for i, j in enumerate(mixed_problem.joint_ids)
        if mixed_problem.model.joint(j).name.startswith("ff")
    ]
    assert np.all(jac[:, 5][..., ff_cols] == 0.0)
    assert np.all(jac[:, 1][..., ff_cols] == 0.0)


def test_forward_points_rejects_bad_shape(problem):
    with pytest.raises(IKProblemError, match="shape"):
        forward_points(problem, np.zeros(problem.n_dof))


_UNEVEN_XML = """
<mujoco><worldbody><body name="base" pos="0 0 0.1"><joint name="b0" axis="0 0 1"/>
  <geom size="0.01"/>
  <body name="a1" pos="0.05 0 0"><joint name="a1" axis="0 1 0"/>
    <joint name="a1b" axis="1 0 0" pos="0 0.01 0"/><geom size="0.01"/>
    <body name="a2"><joint name="a2" axis="0 1 0" pos="0.03 0 0"/><geom size="0.01"/>
      <site name="ta" pos="0.02 0 0"/></body></body>
  <body name="c1" pos="-0.05 0 0"><joint name="c1" axis="0 1 0" pos="0.01 0 0"/>
    <geom size="0.01"/>
    <body name="c2"><joint name="c2b" type="slide" axis="0 0 1"/>
      <joint name="c2" axis="0 1 0" pos="-0.03 0 0"/><geom size="0.01"/>
      <site name="tc" pos="-0.02 0 0"/></body></body>
</body></worldbody></mujoco>
"""


def test_levels_with_uneven_joints_match_mj_kinematics():
    """Siblings with different joint lists (groups that update part of a level in place, here
    at the parents' origins), and targets on the parents of such a level."""
    model = mujoco.MjModel.from_xml_string(_UNEVEN_XML)
    problem = IKProblem.from_names(model, ["b0", "a1", "a1b", "a2", "c1", "c2b", "c2"], ["ta"])
    problem = IKProblem(
        model=model,
        qpos_indices=problem.qpos_indices,
        targets=(
            *problem.targets,
            TipTarget("site", model.site("tc").id),
            TipTarget("body", model.body("a1").id, np.array([0.01, 0.0, 0.02])),
            TipTarget("body", model.body("c1").id),
        ),
    )
    q = np.random.default_rng(5).uniform(-1.0, 1.0, size=(6, problem.n_dof))
    points = forward_points(problem, q)
    jac = point_jacobians(problem, q)
    for b in range(len(q)):
        data, expected = _mujoco_points(problem, q[b])
        np.testing.assert_allclose(points[b], expected, atol=1e-12, rtol=0)
        for t, target in enumerate(problem.targets):
            jacp = np.zeros((3, model.nv))
            mujoco.mj_jac(model, data, jacp, None, expected[t], _body_of(problem, target))
            np.testing.assert_allclose(jac[b, t], jacp[:, problem.dof_indices], atol=1e-12)
