"""Object tilt as every rollout and push check measures it."""

import numpy as np
from scipy.spatial.transform import Rotation

from stages.relocation.contact import quat_to_mat, rest_up, tilt_cos


def _wxyz(rot: Rotation) -> np.ndarray:
    x, y, z, w = rot.as_quat()
    return np.array([w, x, y, z])


def _tilt(rot: Rotation, rest: Rotation) -> float:
    c = tilt_cos(quat_to_mat(_wxyz(rot)), rest_up(_wxyz(rest)))
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def test_turning_about_the_vertical_is_no_tilt_for_any_rest_pose():
    upright = Rotation.identity()
    lying = Rotation.from_euler("y", 90, degrees=True)  # a stick on its side
    for rest in (upright, lying, Rotation.from_euler("xz", [30, 50], degrees=True)):
        for yaw in (0.0, 30.0, 90.0, 170.0):
            turned = Rotation.from_euler("z", yaw, degrees=True) * rest
            assert _tilt(turned, rest) < 1e-6


def test_tipping_from_rest_is_measured_whatever_the_heading():
    for rest in (Rotation.identity(), Rotation.from_euler("y", 90, degrees=True)):
        for yaw in (0.0, 45.0):
            for tip in (5.0, 25.0, 80.0):
                # tipped about a horizontal axis (world x) after turning about the vertical
                pose = (
                    Rotation.from_euler("x", tip, degrees=True)
                    * Rotation.from_euler("z", yaw, degrees=True)
                    * rest
                )
                assert abs(_tilt(pose, rest) - tip) < 1e-6
