import numpy as np
import pytest

from stages.ik import IKProblem, IKProblemError, TipTarget
from tests.stages.ik.hand_model import FINGER_TIPS, hand_joint_names


def test_from_names_sorts_joints_into_dof_order(model):
    joints = hand_joint_names(model)[::-1]
    weights = np.arange(len(joints), dtype=float)  # given in the order of joint_names
    problem = IKProblem.from_names(model, joints, FINGER_TIPS, posture_weights=weights)
    assert np.all(np.diff(problem.dof_indices) > 0)
    # the weight given for the last name (the first joint "tx") must land on dof column 0
    assert problem.posture_weights[0] == weights[-1]
    assert problem.qpos_indices[0] == model.joint("tx").qposadr[0]
    assert np.isinf(problem.lower).sum() == 0
    np.testing.assert_array_equal(problem.lower[:3], [-0.3, -0.3, -0.3])


def test_full_qpos_keeps_fixed_joints(problem, model):
    q = np.full(problem.n_dof, 0.1)
    full = problem.full_qpos(q[None])[0]
    np.testing.assert_array_equal(full[problem.qpos_indices], q)
    np.testing.assert_array_equal(full[:7], model.qpos0[:7])


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"qpos_indices": [0]}, "not a hinge/slide joint address"),
        ({"qpos_indices": [8, 7]}, "dof order"),
        ({"qpos_indices": [7, 7]}, "duplicates"),
        ({"qpos_indices": []}, "at least one joint"),
        ({"targets": ()}, "non-empty"),
        ({"targets": (TipTarget("site", 99),)}, "out of range"),
        ({"target_weights": [1.0, 2.0]}, "target_weights must be 3"),
        ({"posture_weights": -1.0}, ">= 0"),
        ({"fixed_qpos": np.zeros(3)}, "fixed_qpos must be"),
    ],
)
def test_invalid_problems_raise(problem, model, kwargs, message):
    base = {"model": model, "qpos_indices": problem.qpos_indices, "targets": problem.targets}
    with pytest.raises(IKProblemError, match=message):
        IKProblem(**{**base, **kwargs})


def test_invalid_tip_target_and_names(model):
    with pytest.raises(IKProblemError, match="valid: \\('site', 'body'\\)"):
        TipTarget("geom", 0)
    with pytest.raises(IKProblemError, match="local_offset"):
        TipTarget("site", 0, np.zeros(2))
    with pytest.raises(IKProblemError, match="no site named 'nope'"):
        IKProblem.from_names(model, ["tx"], ["nope"])
