"""Force-closure (Ferrari–Canny epsilon) quality of frictional point contacts."""

import numpy as np
import pytest

from stages.contacts.quality import cone_edges, epsilon_quality, primitive_wrenches

R = 0.04


def _ring(degrees, z=0.0):
    a = np.deg2rad(np.asarray(degrees, dtype=float))
    points = np.c_[R * np.cos(a), R * np.sin(a), np.full(len(a), z)]
    normals = np.c_[np.cos(a), np.sin(a), np.zeros(len(a))]
    return points, normals


def test_cone_edges_push_inward_with_tangential_reach_mu():
    n = np.array([0.3, -0.4, 0.866])
    n /= np.linalg.norm(n)
    e = cone_edges(n, 0.7, edges=6)
    np.testing.assert_allclose(e @ n, -1.0)
    tangential = e + n
    np.testing.assert_allclose(np.linalg.norm(tangential, axis=1), 0.7)
    np.testing.assert_allclose(tangential.sum(axis=0), 0.0, atol=1e-12)  # spread evenly


def test_wrench_torques_are_about_the_centre_per_radius():
    p, n = np.array([[0.0, 0.05, 0.0]]), np.array([[0.0, 1.0, 0.0]])
    w = primitive_wrenches(p, n, 0.0, np.zeros(3), 0.1, edges=4)
    np.testing.assert_allclose(w[0], [0, -1, 0, 0, 0, 0], atol=1e-12)  # through the centre
    w = primitive_wrenches(p, n, 0.0, np.array([0.01, 0.0, 0.0]), 0.1, edges=4)
    np.testing.assert_allclose(w[0, 3:], np.cross([-0.01, 0.05, 0], [0, -1, 0]) / 0.1)


def test_three_contacts_round_a_cylinder_close_with_friction_only():
    p, n = _ring([0, 120, 240])
    q = [epsilon_quality(p, n, mu, np.zeros(3), R) for mu in (0.0, 0.2, 0.5, 1.0)]
    assert q[0] == 0.0  # frictionless: nothing resists a twist about the axis
    assert 0 < q[1] < q[2] < q[3]  # wider cones resist more


def test_grasps_that_leave_a_wrench_free_score_zero():
    centre = np.zeros(3)
    p, n = _ring([0, 180])  # a two-point pinch turns about the line through its contacts
    assert epsilon_quality(p, n, 1.0, centre, R) == 0.0
    p, n = _ring([0, 30, 60])  # every push from one side
    assert epsilon_quality(p, n, 1.0, centre, R) == 0.0
    p, n = _ring([0])
    assert epsilon_quality(p, n, 1.0, centre, R) == 0.0
    p, n = _ring([0, 120, 240])
    far = np.array([0.0, 0.0, 10 * R])  # the cones cannot hold a body whose centre is far off
    assert epsilon_quality(p, n, 1.0, far, R) < epsilon_quality(p, n, 1.0, centre, R)


def test_quality_moves_with_the_object_and_the_thumb_opposition():
    p, n = _ring([0, 120, 240])
    shift = np.array([0.3, -0.2, 0.5])
    a = epsilon_quality(p, n, 0.8, np.zeros(3), R)
    assert epsilon_quality(p + shift, n, 0.8, shift, R) == pytest.approx(a, rel=1e-9)
    # thumb + two fingers: evenly spread (120 degrees apart) beats bunched or side-on fingers
    even, bunched, side = (
        epsilon_quality(*_ring([180, -d, d]), 0.8, np.zeros(3), R) for d in (60, 10, 85)
    )
    assert even > side > bunched > 0


def test_a_zero_radius_is_an_error():
    p, n = _ring([0, 120, 240])
    with pytest.raises(ValueError, match="radius"):
        epsilon_quality(p, n, 1.0, np.zeros(3), 0.0)
