"""stages.sim.grasp_sites: the ray march that queries only live rays equals marching every ray."""

import numpy as np
import pytest

from stages.sim import grasp_sites
from stages.sim.grasp_sites import GraspSite, site_targets
from stages.sim.surface import ObjectSurface
from tests.stages.sim.test_surface import MULTI


def _march_every_ray(surface, start, direction, depth):
    """The reference rule: every ray queried at every step."""
    t = np.zeros(len(start))
    for _ in range(grasp_sites._MARCH_STEPS):
        near = surface.nearest(start + t[:, None] * direction)
        live = (near.distance > grasp_sites._MARCH_TOL) & (t < depth)
        if not live.any():
            break
        t = np.where(live, np.minimum(t + np.maximum(near.distance, 0.0), depth), t)
    back = np.maximum(t - grasp_sites._MARCH_BACK, 0.0)
    near = surface.nearest(start + back[:, None] * direction)
    return near.point, near.normal


@pytest.fixture(scope="module")
def surface(tmp_path_factory):
    path = tmp_path_factory.mktemp("obj") / "object.xml"
    path.write_text(MULTI)
    return ObjectSurface(path)


def test_march_equals_marching_every_ray(surface):
    rng = np.random.default_rng(0)
    ended = 0
    for _ in range(30):
        n = int(rng.integers(1, 7))
        direction = rng.normal(size=(n, 3))
        direction /= np.linalg.norm(direction, axis=1)[:, None]
        start = -direction * rng.uniform(0.05, 0.12, size=(n, 1)) + rng.normal(0, 0.01, (n, 3))
        depth = rng.uniform(0.005, 0.15, size=n)  # some rays stop at depth, others on a hull
        got = grasp_sites._march(surface, start, direction, depth)
        ref = _march_every_ray(surface, start, direction, depth)
        assert all(np.array_equal(a, b) for a, b in zip(got, ref, strict=True))
        ended += int((np.abs(surface.nearest(got[0]).distance) < 1e-4).sum())
    assert ended > 20  # rays do reach the surface


def test_site_targets_with_the_reference_march(surface, monkeypatch):
    site = GraspSite(np.array([1.0, 0.0, 0.0]), np.zeros(3), 0.04, 0.04, False, False)
    across = np.array([0.0, 1.0, 0.0])
    offsets = np.array([0.03, 0.01, -0.01, -0.03])
    for flat in (False, True):
        s = site._replace(flat=flat)
        got = site_targets(surface, s, across, offsets)
        monkeypatch.setattr(grasp_sites, "_march", _march_every_ray)
        ref = site_targets(surface, s, across, offsets)
        monkeypatch.undo()
        assert all(np.array_equal(a, b) for a, b in zip(got, ref, strict=True))
        assert got[0].shape == (5, 3)
