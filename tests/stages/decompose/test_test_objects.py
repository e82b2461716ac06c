"""Issue 30's test categories in the procedural catalog: dimensions, masses, the shell shape."""

from pathlib import Path

import numpy as np
import pytest
import trimesh
import yaml

from stages.decompose.procedural import generate
from stages.decompose.split import TEST_OBJECTS

REPO = Path(__file__).resolve().parents[3]
CATALOG = {
    e["id"]: e
    for e in yaml.safe_load((REPO / "assets/objects/catalog.yaml").read_text())["objects"]
}

#: published / stated outer dimensions [m] and the mass range [kg] each must weigh
EXPECTED = {
    "brick": ((0.0638, 0.0318, 0.0192 + 0.0045), (0.005, 0.05)),  # Duplo 2x4 + studs
    "mouse": ((0.115, 0.060, 0.038), (0.06, 0.13)),
    "book_hardcover": ((0.230, 0.155, 0.025), (0.4, 0.9)),
    "keyboard": ((0.440, 0.130, 0.030), (0.4, 0.9)),
    "can_large": ((0.102, 0.102, 0.139), (0.414, 0.414)),
    "can_small": ((0.066, 0.066, 0.101), (0.349, 0.349)),
}


def test_every_test_category_is_a_catalog_object_of_its_dimensions_and_a_real_mass():
    assert set(EXPECTED) == set(TEST_OBJECTS)
    for object_id, (dims, (lo, hi)) in EXPECTED.items():
        entry = CATALOG[object_id]
        mesh = generate(entry["shape"], entry["dims"])
        tm = trimesh.Trimesh(mesh.vertices, mesh.faces)
        assert tm.is_watertight, object_id
        np.testing.assert_allclose(tm.extents, dims, atol=1e-3, err_msg=object_id)
        mass = entry.get("mass") or entry["density"] * tm.volume
        assert lo <= mass <= hi, (object_id, mass)


def test_shell_is_a_dome_on_a_skirt_and_checks_its_base():
    mesh = generate("shell", {"size": [0.1, 0.05, 0.04], "base": 0.01})
    tm = trimesh.Trimesh(mesh.vertices, mesh.faces)
    # elliptic cylinder + half ellipsoid: pi a b (base + 2/3 (h - base)), 48-gon
    want = np.pi * 0.05 * 0.025 * (0.01 + 2 / 3 * 0.03)
    assert tm.volume == pytest.approx(want, rel=0.02)
    assert tm.bounds[0][2] == pytest.approx(0.0, abs=1e-9)  # rests on z = 0
    top = tm.vertices[tm.vertices[:, 2] > 0.039]
    assert np.abs(top[:, :2]).max() < 0.02  # rounded: the top is a small cap, not a slab
    with pytest.raises(ValueError, match=r"shell base=0.05 must be in \(0, height=0.04\)"):
        generate("shell", {"size": [0.1, 0.05, 0.04], "base": 0.05})
    with pytest.raises(ValueError, match="needs dimension 'base'"):
        generate("shell", {"size": [0.1, 0.05, 0.04]})
