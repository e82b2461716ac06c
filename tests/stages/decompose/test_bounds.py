"""Least volume convex pieces add to a thin shell (stages/decompose/bounds.py)."""

import math

import pytest

from stages.decompose.bounds import revolution_profile, shell_excess_bound
from stages.decompose.procedural import generate

BOWL = {"diameter": 0.159, "height": 0.053, "wall": 0.004, "foot_cut": 0.002}


def _inner_sphere(d):
    """Radius and inner-zone area of the procedural bowl's inner sphere."""
    a, h, wall, cut = d["diameter"] / 2, d["height"], d["wall"], d["foot_cut"]
    radius = (a * a + (h + cut) ** 2) / (2 * (h + cut)) - wall
    lowest = (radius + wall - cut) - radius  # inner sphere's lowest point above the base
    return radius, 2 * math.pi * radius * (h - lowest)


def test_spherical_bowl_matches_the_closed_form():
    mesh = generate("bowl", BOWL)
    radius, area = _inner_sphere(BOWL)
    bound = shell_excess_bound(mesh, 24)
    # sphere: K = 1/R^2 everywhere, so excess = A^2 / (4 pi R N)
    assert bound.area == pytest.approx(area, rel=0.02)
    assert bound.positive_fraction > 0.95
    assert bound.excess == pytest.approx(area**2 / (4 * math.pi * radius * 24), rel=0.06)
    # halving the excess takes twice the pieces
    assert bound.hulls_for(bound.excess) == pytest.approx(24, abs=1)
    assert bound.hulls_for(bound.excess / 2) == pytest.approx(48, abs=1)


def test_excess_scales_with_volume_and_thicker_walls_do_not_lower_it():
    base = shell_excess_bound(generate("bowl", BOWL), 24)
    big = shell_excess_bound(generate("bowl", {k: 2 * v for k, v in BOWL.items()}), 24)
    assert big.excess == pytest.approx(8 * base.excess, rel=0.05)  # a volume: length^3
    # a thicker wall shrinks the inner sphere a little: the cap volume barely moves
    thick = shell_excess_bound(generate("bowl", dict(BOWL, wall=0.006)), 24)
    assert thick.excess == pytest.approx(base.excess, rel=0.1)


def test_profile_follows_the_inner_wall():
    mesh = generate("bowl", BOWL)
    radius, _ = _inner_sphere(BOWL)
    prof = revolution_profile(mesh, samples=60_000)  # (P, 2)
    centre_z = radius + BOWL["wall"] - BOWL["foot_cut"]
    dist = [math.hypot(r, z - centre_z) for r, z in prof]
    assert max(abs(d - radius) for d in dist) < 0.002


def test_bad_arguments_raise():
    mesh = generate("bowl", BOWL)
    with pytest.raises(ValueError, match="n_hulls"):
        shell_excess_bound(mesh, 0)
    with pytest.raises(ValueError, match="smooth"):
        shell_excess_bound(mesh, 24, smooth=0.9)
    with pytest.raises(ValueError, match="excess"):
        shell_excess_bound(mesh, 24, samples=20_000).hulls_for(0.0)
