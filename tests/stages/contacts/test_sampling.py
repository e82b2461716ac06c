"""stages.contacts.sampling helpers: the 3-vector cross product is numpy's, bit for bit."""

import numpy as np

from stages.contacts.sampling import _cross3, _frame


def test_cross3_is_numpys_cross_bit_for_bit():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(2, 500, 3)) * rng.choice([1e-8, 1.0, 1e3], size=(2, 500, 1))
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(_cross3(x, y), np.cross(x, y))


def test_frame_is_a_rotation_with_the_palm_facing_minus_u():
    rng = np.random.default_rng(1)
    for u in [*rng.normal(size=(50, 3)), np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, -1.0])]:
        u = u / np.linalg.norm(u)
        r = _frame(u, float(rng.uniform(0, 2 * np.pi)))
        assert np.allclose(r.T @ r, np.eye(3), atol=1e-12) and np.isclose(np.linalg.det(r), 1.0)
        assert np.allclose(r[:, 2], u)  # columns (f, s, -n) with n = -u
