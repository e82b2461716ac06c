"""Face-count reduction that reaches its target (stages/decompose/simplify.py, mesh.decimate)."""

import numpy as np
import pytest
import trimesh

from stages.decompose.mesh import clean_mesh, decimate
from stages.decompose.procedural import TriMesh
from stages.decompose.simplify import cluster_to, cluster_vertices, quadric


def _uv_ellipsoid(faces: int) -> TriMesh:
    """A UV ellipsoid: pole fans of slivers, where quadric decimation alone stalls."""
    k = int((faces / 4) ** 0.5)
    m = trimesh.creation.uv_sphere(radius=1.0, count=[k, k])
    m.apply_scale([0.04, 0.03, 0.05])
    return clean_mesh(TriMesh(np.asarray(m.vertices), np.asarray(m.faces)))


ELLIPSOID_VOLUME = 4 / 3 * np.pi * 0.04 * 0.03 * 0.05


def _volume(mesh: TriMesh) -> float:
    return float(trimesh.Trimesh(mesh.vertices, mesh.faces, process=False).volume)


@pytest.fixture(scope="module")
def sphere():
    return _uv_ellipsoid(120_000)


def test_quadric_alone_stalls_on_slivers_and_decimate_still_meets_the_target(sphere):
    # the failure decimate guards against (issue 25: 2,000 asked, 33,076 given). Measured:
    # 120k faces -> 2,208 faces at 59 % of the volume; 200k -> 7,350 at 42 %
    stalled = clean_mesh(quadric(sphere, 2000))
    assert len(stalled.faces) > 2000 and _volume(stalled) < 0.8 * ELLIPSOID_VOLUME
    coarse = decimate(sphere, 2000)
    assert 1500 <= len(coarse.faces) <= 2000
    assert _volume(coarse) == pytest.approx(ELLIPSOID_VOLUME, rel=0.03)
    assert trimesh.Trimesh(coarse.vertices, coarse.faces, process=False).is_watertight


def test_clustering_is_monotone_enough_and_bounded(sphere):
    out = cluster_to(sphere, 5000)
    assert 2500 <= len(out.faces) <= 5000
    coarser = cluster_vertices(sphere, 20)
    assert len(coarser.faces) < len(out.faces)
    assert cluster_to(sphere, len(sphere.faces)) is sphere  # nothing to do
    lo, hi = sphere.vertices.min(0), sphere.vertices.max(0)
    assert (out.vertices >= lo - 1e-12).all() and (out.vertices <= hi + 1e-12).all()


def test_decimate_keeps_a_well_shaped_mesh_as_quadric_decimation_gives_it():
    ico = trimesh.creation.icosphere(subdivisions=4)
    mesh = clean_mesh(TriMesh(np.asarray(ico.vertices) * 0.05, np.asarray(ico.faces)))
    expected = clean_mesh(quadric(mesh, 1000), "decimated")
    got = decimate(mesh, 1000)
    np.testing.assert_array_equal(got.faces, expected.faces)
    np.testing.assert_array_equal(got.vertices, expected.vertices)
    assert decimate(mesh, 0) is mesh and decimate(mesh, len(mesh.faces)) is mesh
