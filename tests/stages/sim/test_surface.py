"""stages.sim.surface: the batched nearest-point query equals the one-point-at-a-time rule.

:meth:`ObjectSurface.nearest` computes the hulls' lower bounds, the normals and the step-out of
on-surface queries for all points at once; :meth:`ObjectSurface.nearest_serial` is the rule it
replaces (one point at a time), and with ``prune`` off every hull is queried. Equality is exact
(``np.array_equal``): the contacts stage's artifact must stay bit for bit the same.
"""

from pathlib import Path

import numpy as np
import pytest

from stages.sim.surface import ObjectSurface, SurfacePoint

# four box hulls and a tetrahedron mesh hull: enough hulls (>= 3) for the pruning to act
MULTI = """<mujoco model="multi"><asset>
<mesh name="tet" vertex="0 0 0  0.03 0 0  0 0.03 0  0 0 0.03"/></asset><worldbody>
<body name="object"><freejoint name="object_free"/>
<inertial pos="0 0 0" mass="0.2" diaginertia="2e-4 2e-4 2e-4"/>
<geom name="hull_000" type="box" size="0.03 0.02 0.04" pos="0 0 0" density="0"/>
<geom name="hull_001" type="box" size="0.01 0.03 0.01" pos="0.04 0 0.03" density="0"/>
<geom name="hull_002" type="box" size="0.02 0.02 0.01" pos="-0.03 0.03 -0.02" density="0"/>
<geom name="hull_003" type="box" size="0.01 0.01 0.02" pos="0 -0.04 0.02" euler="0.3 0 0.5"
      density="0"/>
<geom name="hull_004" type="mesh" mesh="tet" pos="0.01 0.02 0.04" density="0"/>
<geom name="visual" type="box" size="0.05 0.05 0.05" contype="0" conaffinity="0"
      density="0"/></body></worldbody></mujoco>"""

SINGLE = MULTI.replace(
    'type="box" size="0.01 0.03 0.01"',
    'type="box" contype="0" conaffinity="0" size="0.01 0.03 0.01"',
)


def _surface(tmp_path_factory, text: str) -> ObjectSurface:
    path: Path = tmp_path_factory.mktemp("obj") / "object.xml"
    path.write_text(text)
    return ObjectSurface(path)


@pytest.fixture(scope="module")
def multi(tmp_path_factory):
    return _surface(tmp_path_factory, MULTI)


def _queries(surface: ObjectSurface, rng) -> np.ndarray:
    """Outside, inside and exactly-on-surface points (the latter take the step-out branch)."""
    lo, hi = surface.bbox
    free = rng.uniform(lo - 0.03, hi + 0.03, size=(200, 3))
    on = surface.nearest_serial(free[:40]).point
    return np.concatenate([free, on, surface.vertices[:10]])


def _equal(a: SurfacePoint, b: SurfacePoint) -> bool:
    return all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))


def test_batched_nearest_is_the_serial_rule_bit_for_bit(multi):
    assert len(multi.hulls) == 5  # the pruned branch
    pts = _queries(multi, np.random.default_rng(0))
    for distmax in (1.0, 0.2):
        got = multi.nearest(pts, distmax)
        assert _equal(got, multi.nearest_serial(pts, distmax))
        # and row by row: a point's answer does not depend on the others in its batch
        assert all(
            _equal(multi.nearest(p[None], distmax), multi.nearest_serial(p[None], distmax))
            for p in pts[::17]
        )
    near = multi.nearest(pts)
    assert (near.distance < 0).any() and (near.distance > 0.01).any()  # inside and outside
    assert np.allclose(np.linalg.norm(near.normal, axis=1), 1.0)  # every normal found
    # most on-surface queries (some hull points lie inside another hull): the step-out branch
    assert (np.abs(near.distance[200:240]) < 1e-9).sum() > 20


def test_batched_nearest_equals_every_hull_queried(multi):
    pts = _queries(multi, np.random.default_rng(1))
    got = multi.nearest(pts)
    multi.prune = False  # the reference: every hull, one point at a time
    try:
        ref = multi.nearest(pts)
    finally:
        multi.prune = True
    assert _equal(got, ref)


def test_single_and_two_hull_objects_take_the_unpruned_branch(tmp_path_factory):
    two = _surface(
        tmp_path_factory,
        MULTI.replace('<geom name="hull_002"', '<geom name="x2" contype="0" conaffinity="0"')
        .replace('<geom name="hull_003"', '<geom name="x3" contype="0" conaffinity="0"')
        .replace('<geom name="hull_004"', '<geom name="x4" contype="0" conaffinity="0"'),
    )
    assert len(two.hulls) == 2
    pts = _queries(two, np.random.default_rng(2))
    assert _equal(two.nearest(pts), two.nearest_serial(pts))
    assert two.nearest(np.zeros((0, 3))).point.shape == (0, 3)


def test_queries_beyond_the_radius_and_at_the_centre_end(tmp_path_factory):
    """A hollow object (a box shell: its bbox centre is in the cavity, far from every wall) with
    a search radius shorter than that: both rules report the radius and a zero normal instead
    of stepping out without end, and agree bit for bit."""
    walls = [("0.05 0.05 0.005", "0 0 -0.045"), ("0.05 0.05 0.005", "0 0 0.045")]
    walls += [("0.005 0.05 0.05", "0.045 0 0"), ("0.005 0.05 0.05", "-0.045 0 0")]
    geoms = "".join(
        f'<geom name="hull_{i:03d}" type="box" size="{s}" pos="{p}" density="0"/>'
        for i, (s, p) in enumerate(walls)
    )
    shell = _surface(
        tmp_path_factory,
        '<mujoco model="shell"><worldbody><body name="object"><freejoint/>'
        '<inertial pos="0 0 0" mass="0.2" diaginertia="2e-4 2e-4 2e-4"/>'
        f"{geoms}</body></worldbody></mujoco>",
    )
    lo, hi = shell.bbox
    centre = (lo + hi) / 2
    pts = np.stack([centre, centre + [0.0, 0.0, 0.01], centre + [0.0, 0.5, 0.0]])
    for distmax in (0.01, 0.02):
        got = shell.nearest(pts, distmax)
        assert _equal(got, shell.nearest_serial(pts, distmax))
        assert np.array_equal(got.distance, np.full(3, distmax))
        assert np.array_equal(got.normal, np.zeros((3, 3)))
    near = shell.nearest(pts)  # within the default radius: the walls are found
    assert np.allclose(near.distance[:2], [0.04, 0.03], atol=1e-4) and near.distance[2] > 0.4
    assert np.allclose(np.linalg.norm(near.normal, axis=1), 1.0)
