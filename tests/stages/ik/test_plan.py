import numpy as np

from stages.ik.plan import HINGE, SLIDE, plan_of


def test_plan_visits_every_optimised_joint_once(problem):
    plan = plan_of(problem)
    assert plan_of(problem) is plan  # cached per problem
    columns = [
        int(c)
        for level in plan.levels
        for group in level.groups
        if group.kind in (HINGE, SLIDE)
        for c in group.columns
        if c >= 0
    ]
    assert sorted(columns) == list(range(problem.n_dof))


def test_plan_rotation_terms_are_rodrigues(problem):
    """Row j of the plan's per-joint terms: I, [a]x, [a]x^2 for a hinge, zero for a slide."""
    plan = plan_of(problem)
    assert len(plan.joint_values) == len(plan.rodrigues) == len(plan.joint_qpos0)
    for level in plan.levels:
        for group in level.groups:
            terms = plan.rodrigues[group.start : group.start + len(group.local)]
            for (eye, k, k2), axis in zip(terms, group.axis, strict=True):
                if group.kind == SLIDE:
                    assert not np.any(eye) and not np.any(k) and not np.any(k2)
                    continue
                np.testing.assert_array_equal(eye, np.eye(3))
                np.testing.assert_allclose(k @ np.array([1.0, 2.0, 3.0]), np.cross(axis, [1, 2, 3]))
                np.testing.assert_allclose(k2, np.outer(axis, axis) - np.eye(3), atol=1e-12)


def test_plan_ancestors_follow_the_tree(problem, model):
    plan = plan_of(problem)
    assert plan.ancestor[:, :6].all()  # the wrist moves every tip
    names = [model.joint(j).name for j in problem.joint_ids]
    for t, finger in enumerate(("ff", "mf", "th")):
        own = np.array([n.startswith(finger) for n in names])
        np.testing.assert_array_equal(plan.ancestor[t, 6:], own[6:])
