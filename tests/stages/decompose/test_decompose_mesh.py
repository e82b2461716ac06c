"""Mesh loading, cleaning, unit checks and filled volume (stages/decompose/mesh.py)."""

import numpy as np
import pytest
import trimesh

from stages.decompose.mesh import (
    MeshError,
    check_units,
    clean_mesh,
    load_mesh,
    mass_properties,
    winding_number,
)
from stages.decompose.procedural import TriMesh


def _write_seamed_box(path, size=(0.04, 0.06, 0.02)):
    """OBJ of a box whose 6 faces have their own vertices (texture seams), with vt/vn and an
    absent material library, as real scans have."""
    box = trimesh.creation.box(size)
    lines = ["mtllib missing.mtl", "usemtl missing"]
    n = 0
    for a, b, c in box.faces:
        for k in (a, b, c):
            lines.append("v {} {} {}".format(*box.vertices[k]))
            lines.append("vt 0.5 0.5")
        lines.append(f"f {n + 1}/{n + 1} {n + 2}/{n + 2} {n + 3}/{n + 3}")
        n += 3
    path.write_text("\n".join(lines) + "\n")
    return float(np.prod(size))


def test_seamed_scan_loads_merges_and_is_closed(tmp_path):
    volume = _write_seamed_box(tmp_path / "box.obj")
    raw = load_mesh(tmp_path / "box.obj")
    assert len(raw.vertices) == 36  # every corner repeated per face
    mesh = clean_mesh(raw)
    assert len(mesh.vertices) == 8 and len(mesh.faces) == 12
    mp = mass_properties(mesh)
    assert mp.method == "closed"
    assert mp.volume == pytest.approx(volume, rel=1e-9)


def test_clean_fixes_flipped_faces():
    box = trimesh.creation.box((1, 2, 3))
    faces = box.faces.copy()
    faces[:5] = faces[:5, ::-1]  # inconsistent winding
    mesh = clean_mesh(TriMesh(box.vertices, faces))
    assert mass_properties(mesh).volume == pytest.approx(6.0)


def test_open_mesh_filled_volume_by_hole_fill_and_winding_number():
    sphere = trimesh.creation.icosphere(3, radius=0.05)
    exact = sphere.volume
    keep = sphere.faces[sphere.triangles_center[:, 2] < 0.045]  # cut a cap off -> open
    mp = mass_properties(TriMesh(sphere.vertices, keep))
    assert mp.method == "hole_filled"
    assert mp.volume == pytest.approx(exact, rel=0.01)
    w = winding_number(TriMesh(sphere.vertices, keep), np.array([[0, 0, 0], [0, 0, 0.2]]))
    assert w[0] == pytest.approx(1.0, abs=0.05) and abs(w[1]) < 0.05


def test_inertia_of_box_matches_closed_form():
    box = trimesh.creation.box((0.1, 0.2, 0.3))
    mp = mass_properties(TriMesh(box.vertices, box.faces))
    expected = np.diag([0.2**2 + 0.3**2, 0.1**2 + 0.3**2, 0.1**2 + 0.2**2]) * 0.006 / 12
    np.testing.assert_allclose(mp.inertia, expected, atol=1e-12)


@pytest.mark.parametrize(
    ("content", "needle"),
    [
        ("", "empty"),
        ("hello, this is not a mesh\n", "not a mesh"),
        ("v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n", "NaN"),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 7\n", "out of range"),
    ],
)
def test_bad_files_raise_one_line_mesh_error(tmp_path, content, needle):
    path = tmp_path / "bad.obj"
    path.write_text(content)
    with pytest.raises(MeshError, match=needle) as info:
        load_mesh(path)
    assert "\n" not in str(info.value) and str(path) in str(info.value)


def test_binary_garbage_stl_is_rejected(tmp_path):
    path = tmp_path / "bad.stl"
    path.write_bytes(bytes(range(256)) * 3)
    with pytest.raises(MeshError, match="bad.stl"):
        load_mesh(path)


def test_units():
    box = trimesh.creation.box((80.0, 60.0, 100.0))  # a mug-sized object in millimetres
    mm = TriMesh(box.vertices, box.faces)
    with pytest.raises(MeshError, match="looks like millimetres"):
        check_units(mm, "auto_reject", 0.002, 1.5, "mug.obj")
    converted = check_units(mm, "auto_convert", 0.002, 1.5)
    assert converted.scale == 1e-3 and np.ptp(converted.mesh.vertices[:, 2]) == pytest.approx(0.1)
    assert check_units(mm, "mm", 0.002, 1.5).scale == 1e-3
    metres = TriMesh(box.vertices * 1e-3, box.faces)
    assert check_units(metres, "auto_reject", 0.002, 1.5).scale == 1.0
    with pytest.raises(MeshError, match="plausible range"):
        check_units(TriMesh(box.vertices * 1e3, box.faces), "auto_convert", 0.002, 1.5)
