"""End-to-end decompose_object, sources and cache keys (stages/decompose/core.py, sources.py)."""

import dataclasses
import hashlib
import json
import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import numpy as np
import pytest
import trimesh

from pipeline.errors import ConfigError
from stages.decompose import (
    DecomposeConfig,
    MeshError,
    ObjectSource,
    SelfCheckError,
    decompose_object,
    list_sources,
    source_key,
)
from stages.decompose.split import SplitSection

REPO = Path(__file__).resolve().parents[3]
#: the real scans beside the checkout (../shared/ycb; from a worktree in wt/, ../../shared/ycb)
YCB = next(
    (p for p in (REPO.parent / "shared" / "ycb", REPO.parents[1] / "shared" / "ycb") if p.is_dir()),
    REPO.parent / "shared" / "ycb",
)

#: Cheap CoACD settings so the whole procedural set runs in seconds (no room to adapt: the
#: fixed pipeline's hulls, measured; tests/stages/decompose/test_adaptive.py adapts).
CHEAP = DecomposeConfig(
    scales=(),
    decimate_faces=300,
    threshold=0.15,
    max_convex_hull=6,
    hull_cap=6,
    min_threshold=0.15,
    resolution=500,
    mcts_nodes=5,
    mcts_iterations=10,
    mcts_max_depth=1,
    settle_time=0.5,
)


@pytest.fixture(scope="module")
def procedural(tmp_path_factory):
    root = tmp_path_factory.mktemp("procedural")
    out = {}
    for src in list_sources(CHEAP, REPO):
        d = root / src.object_id
        d.mkdir()
        out[src.object_id] = (d, decompose_object(src, CHEAP, d))
    return out


def test_catalog_has_the_required_shapes():
    ids = [s.object_id for s in list_sources(DecomposeConfig(scales=()), REPO)]
    assert ids[:9] == [
        "can_large",
        "can_small",
        "box",
        "book",
        "mug",
        "bowl",
        "ball",
        "stick",
        "brick",
    ]
    assert ids[9:] == ["mouse", "book_hardcover", "keyboard"]  # issue 30's test categories


@pytest.mark.slow
def test_procedural_set_compiles_settles_and_follows_contract(procedural):
    for object_id, (d, props) in procedural.items():
        assert props["self_check"]["ok"], object_id
        assert props["self_check"]["penetration"] < CHEAP.sink_tolerance
        hulls = sorted(p.name for p in d.glob("hull_*.obj"))
        assert hulls == [f"hull_{i:03d}.obj" for i in range(props["hull_count"])]
        assert {p.name for p in d.iterdir()} == {"object.xml", "visual.obj", "props.json", *hulls}
        assert json.loads((d / "props.json").read_text()) == props
        model = mujoco.MjModel.from_xml_path(str(d / "object.xml"))
        assert model.body("object").mass[0] == pytest.approx(props["mass"], rel=1e-6)
        root = ET.parse(d / "object.xml").getroot()
        assert root.get("model") == object_id
        # body origin is the bbox centre: visual vertices are symmetric about 0
        v = trimesh.load(d / "visual.obj", process=False).vertices
        np.testing.assert_allclose(v.min(axis=0), -v.max(axis=0), atol=1e-9)
        np.testing.assert_allclose(v.max(axis=0) - v.min(axis=0), props["extents"], atol=1e-9)
        # the hulls cover the solid (CoACD hulls enclose their parts)
        assert props["hull_volume"] >= 0.97 * props["volume"], object_id


@pytest.mark.slow
def test_catalog_masses_and_volumes_are_physical(procedural):
    can = procedural["can_large"][1]
    assert can["mass"] == pytest.approx(0.414)
    assert can["volume"] == pytest.approx(np.pi * 0.051**2 * 0.139, rel=0.01)  # 48-gon
    brick = procedural["brick"][1]
    assert brick["mass"] == pytest.approx(1050.0 * brick["volume"])
    assert procedural["box"][1]["hull_count"] == 1


@pytest.mark.slow
def test_concave_objects_get_several_hulls(procedural):
    assert procedural["mug"][1]["hull_count"] > 1
    assert procedural["bowl"][1]["hull_count"] > 1


def test_determinism(tmp_path):
    cfg = dataclasses.replace(CHEAP, objects=("bowl",), max_convex_hull=4, threshold=0.2)
    (src,) = list_sources(cfg, REPO)
    timings = {}
    for name in ("a", "b"):
        (tmp_path / name).mkdir()
        decompose_object(src, cfg, tmp_path / name, timings)
    # every file byte for byte, props.json included: it holds no wall-clock data
    for f in sorted((tmp_path / "a").iterdir()):
        assert f.read_bytes() == (tmp_path / "b" / f.name).read_bytes(), f.name
    props = json.loads((tmp_path / "a" / "props.json").read_text())
    assert not {"seconds", "timings"} & set(props)
    assert props["source_sha256"] == src.sha256 and len(src.sha256) == 64
    # the timings go to the caller instead
    assert {"coacd", "self_check", "total"} <= set(timings) and timings["total"] > 0


@pytest.mark.slow
def test_volume_merge_fills_less_of_a_thin_mug_than_coacd_merge(tmp_path):
    base = dataclasses.replace(
        CHEAP, objects=("mug",), max_convex_hull=8, hull_cap=8, threshold=0.1, min_threshold=0.1
    )
    (src,) = list_sources(base, REPO)
    props = {}
    for merge in ("volume", "coacd"):
        (tmp_path / merge).mkdir()
        cfg = dataclasses.replace(base, merge=merge)
        props[merge] = decompose_object(src, cfg, tmp_path / merge)
        assert 1 < props[merge]["hull_count"] <= cfg.max_convex_hull
        assert props[merge]["coacd"]["merge"] == merge
    # both cover the walls; the least-added-volume merge fills less of the hollow inside
    # (measured: 57 % vs 81 % volume error)
    assert props["volume"]["hull_volume"] >= 0.97 * props["volume"]["volume"]
    assert props["volume"]["hull_volume"] < 0.92 * props["coacd"]["hull_volume"]
    # CoACD's own parts are reported: the volume merge starts from more of them and only adds
    # volume (every merged hull contains its parts); CoACD's merge reports its capped hulls
    vol, coa = props["volume"], props["coacd"]
    assert vol["coacd_parts"] > vol["hull_count"]
    assert vol["coacd_parts_volume_error"] < vol["volume_error"]
    assert coa["coacd_parts"] == coa["hull_count"]
    assert coa["coacd_parts_volume_error"] == coa["volume_error"]


def _box_obj(path: Path, size=(0.05, 0.04, 0.03), scale=1.0):
    box = trimesh.creation.box(size)
    box.apply_scale(scale)
    box.export(path)
    return ObjectSource(path.stem, "ycb", str(path))


def test_source_key_changes_with_params_and_content(tmp_path):
    src = _box_obj(tmp_path / "obj_a.obj")
    cfg = DecomposeConfig()
    key = source_key(src, cfg)
    assert key == source_key(src, DecomposeConfig())
    assert key != source_key(src, dataclasses.replace(cfg, seed=1))
    assert key != source_key(src, dataclasses.replace(cfg, threshold=0.06))
    assert key != source_key(src, dataclasses.replace(cfg, friction=0.5))
    # selection params do not shape an object
    assert key == source_key(src, dataclasses.replace(cfg, objects=("obj_a",)))
    _box_obj(tmp_path / "obj_a.obj", size=(0.05, 0.04, 0.031))
    assert key != source_key(src, cfg)
    # a planned source carries its content hash; a file edited after planning is refused
    root = tmp_path / "ycb"
    (root / "001_box" / "google_16k").mkdir(parents=True)
    mesh = root / "001_box" / "google_16k" / "textured.obj"
    _box_obj(mesh)
    (planned,) = list_sources(DecomposeConfig(scales=(), source="ycb", ycb_root=str(root)), REPO)
    assert planned.sha256 == hashlib.sha256(mesh.read_bytes()).hexdigest()
    assert planned.name == "001_box/google_16k/textured.obj"
    _box_obj(mesh, size=(0.05, 0.04, 0.032))
    with pytest.raises(MeshError, match="changed while the run") as info:
        source_key(planned, cfg)
    assert info.value.reason == "source_changed"
    spec = list_sources(cfg, REPO)[0]
    bigger = spec._replace(path_or_spec={**spec.path_or_spec, "mass": 1.0})
    assert source_key(spec, cfg) != source_key(bigger, cfg)


def _flat(path: Path):
    path.write_text("v 0 0 0\nv 0.1 0 0\nv 0 0.1 0\nv 0.1 0.1 0\nf 1 2 3\nf 2 4 3\n")


@pytest.mark.parametrize(
    ("make", "needle", "reason"),
    [
        (lambda p: p.write_text(""), "empty", "empty_mesh"),
        (lambda p: p.write_text("not a mesh at all\n"), "not a mesh", "empty_mesh"),
        (_flat, "zero filled volume", "degenerate_mesh"),
        (lambda p: p.write_text("v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n"), "degenerate", None),
        (lambda p: p.write_text("v 0 0 0\nv 1 0 0\nv 0 nan 1\nf 1 2 3\n"), "NaN", "bad_mesh"),
        (lambda p: _box_obj(p, scale=1000.0), "millimetres", "bad_units"),
    ],
    ids=["empty", "not_a_mesh", "zero_volume", "collinear", "nan", "millimetres"],
)
def test_bad_meshes_raise_and_write_nothing(tmp_path, make, needle, reason):
    path = tmp_path / "bad.obj"
    make(path)
    out = tmp_path / "out"
    out.mkdir()
    with pytest.raises(MeshError, match=needle) as info:
        decompose_object(ObjectSource("bad", "ycb", str(path)), CHEAP, out)
    assert str(path) in str(info.value) and "\n" not in str(info.value)
    assert info.value.reason == (reason or "degenerate_mesh")
    assert list(out.iterdir()) == []


def test_coacd_failure_is_a_mesh_error_naming_the_file(tmp_path, monkeypatch):
    import coacd

    def broken(*args, **kwargs):  # what CoACD raises on input it cannot take
        raise RuntimeError("CoACD: mesh is not 2-manifold\n(details)")

    monkeypatch.setattr(coacd, "run_coacd", broken)
    src = _box_obj(tmp_path / "box.obj")
    out = tmp_path / "out"
    out.mkdir()
    with pytest.raises(MeshError, match=r"box.obj: CoACD failed \(CoACD: mesh is not") as info:
        decompose_object(src, CHEAP, out)
    assert info.value.reason == "coacd_failed" and "\n" not in str(info.value)
    assert list(out.iterdir()) == []


def test_self_check_failure_writes_nothing(tmp_path):
    src = _box_obj(tmp_path / "box.obj")
    out = tmp_path / "out"
    out.mkdir()
    # a settle speed no falling object meets after 0.1 s
    cfg = dataclasses.replace(CHEAP, settle_time=0.1, settle_speed=1e-4, sink_tolerance=1e-5)
    with pytest.raises(SelfCheckError, match="self-check failed"):
        decompose_object(src, cfg, out)
    assert list(out.iterdir()) == []


def test_sources_errors(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        list_sources(
            DecomposeConfig(scales=(), source="ycb", ycb_root=str(tmp_path / "nope")), REPO
        )
    with pytest.raises(ConfigError, match="no scans found"):
        list_sources(DecomposeConfig(scales=(), source="ycb", ycb_root=str(tmp_path)), REPO)
    with pytest.raises(ConfigError, match="unknown catalog id 'teapot'; the 12 valid ids: can_l"):
        list_sources(DecomposeConfig(scales=(), objects=("teapot",)), REPO)
    scan = tmp_path / "077_rubiks_cube" / "google_16k"
    scan.mkdir(parents=True)
    _box_obj(scan / "textured.obj")
    (tmp_path / "notes").mkdir()
    (src,) = list_sources(DecomposeConfig(scales=(), source="ycb", ycb_root=str(tmp_path)), REPO)
    assert src.object_id == "077_rubiks_cube" and src.kind == "ycb"
    cfg = DecomposeConfig(
        scales=(), source="ycb", ycb_root=str(tmp_path), objects=("001_x", "077_rubik")
    )
    with pytest.raises(ConfigError, match="unknown YCB ids '001_x', '077_rubik'; the 1 valid"):
        list_sources(cfg, REPO)
    # a long list is cut, saying how many there are and how to list them
    for i in range(30):
        (tmp_path / f"1{i:02d}_scan" / "google_16k").mkdir(parents=True)
        (tmp_path / f"1{i:02d}_scan" / "google_16k" / "textured.obj").write_text("v 0 0 0\n")
    with pytest.raises(ConfigError, match=r"the 31 valid ids: .*, \.\.\. \(31 in all; list them"):
        list_sources(cfg, REPO)


def test_config_validation():
    with pytest.raises(ValueError, match="decompose.units"):
        DecomposeConfig(units="inch")
    with pytest.raises(ValueError, match="decompose.max_convex_hull"):
        DecomposeConfig(max_convex_hull=0)
    with pytest.raises(ValueError, match="decompose.ycb_root"):
        DecomposeConfig(source="ycb")


@pytest.mark.slow
@pytest.mark.skipif(not YCB.is_dir(), reason="no real YCB scans at ../shared/ycb")
def test_real_scan_decomposes(tmp_path):
    cfg = DecomposeConfig(
        scales=(),
        source="ycb",
        ycb_root=str(YCB),
        objects=("061_foam_brick",),
        decimate_faces=1000,
        mcts_iterations=20,
    )
    (src,) = list_sources(cfg, REPO)
    props = decompose_object(src, cfg, tmp_path)
    assert props["self_check"]["ok"]
    assert 1 <= props["hull_count"] <= cfg.max_convex_hull
    assert props["volume_error"] < 0.15
    assert props["mass"] == pytest.approx(cfg.density * props["volume"])
    np.testing.assert_allclose(props["extents"], [0.053, 0.078, 0.051], atol=0.003)


def test_scaled_variants_follow_each_object_at_the_same_density(tmp_path):
    cfg = dataclasses.replace(
        CHEAP, objects=("can_small", "box"), scales=(0.8, 1.25), split=SplitSection((), ())
    )
    sources = list_sources(cfg, REPO)
    assert [s.object_id for s in sources] == [
        "can_small",
        "box",
        "can_small_x80",
        "box_x80",
        "can_small_x125",
        "box_x125",
    ]
    base, big = sources[0], sources[4]
    assert big.base_id == "can_small" and big.scale == 1.25 and base.scale == 1.0
    assert source_key(big, cfg) != source_key(base, cfg)
    props = {}
    for src in (base, big):
        d = tmp_path / src.object_id
        d.mkdir()
        props[src.object_id] = decompose_object(src, cfg, d)
    p0, p1 = props["can_small"], props["can_small_x125"]
    np.testing.assert_allclose(p1["extents"], 1.25 * np.asarray(p0["extents"]), rtol=1e-6)
    np.testing.assert_allclose(p1["volume"], 1.25**3 * p0["volume"], rtol=0.02)
    np.testing.assert_allclose(p1["mass"], 1.25**3 * p0["mass"], rtol=1e-9)  # catalog mass
    np.testing.assert_allclose(p1["density"], p0["density"], rtol=0.02)
    assert p1["base_id"] == "can_small" and p0["base_id"] == "can_small"
    assert p1["self_check"]["ok"]
    # the variant's body really is bigger in MuJoCo
    m0 = mujoco.MjModel.from_xml_path(str(tmp_path / "can_small" / "object.xml"))
    m1 = mujoco.MjModel.from_xml_path(str(tmp_path / "can_small_x125" / "object.xml"))
    assert m1.body_mass.sum() == pytest.approx(1.25**3 * m0.body_mass.sum(), rel=1e-6)


def test_scales_are_validated():
    for bad, needle in (
        ((1.0,), "object itself"),
        ((1.2, 1.2), "distinct"),
        ((1.201, 1.2), "percent"),
    ):
        with pytest.raises(ValueError, match=needle):
            DecomposeConfig(scales=bad)
    with pytest.raises(ValueError, match="decompose.scales"):
        DecomposeConfig(scales=(10.0,))


@pytest.mark.slow
def test_huge_scan_is_stored_with_a_bounded_visual_mesh(tmp_path):
    """A 200k-face UV ellipsoid with a flat base (quadric decimation alone stalls on its pole
    fans): the stored mesh and CoACD's input keep to their stated face counts."""
    k = 223
    m = trimesh.creation.uv_sphere(radius=1.0, count=[k, k])
    v = np.asarray(m.vertices) * [0.04, 0.03, 0.05]
    v[:, 2] = np.maximum(v[:, 2], -0.03)
    path = tmp_path / "scan.obj"
    trimesh.Trimesh(v, m.faces, process=False).export(path)
    n_faces = len(m.faces)
    assert n_faces > 190_000
    cfg = dataclasses.replace(CHEAP, visual_faces=20_000, decimate_faces=1000)
    (tmp_path / "out").mkdir()
    props = decompose_object(ObjectSource("scan", "ycb", str(path)), cfg, tmp_path / "out")
    visual = (tmp_path / "out" / "visual.obj").read_text().splitlines()
    n_visual = sum(1 for line in visual if line.startswith("f "))
    assert 15_000 <= n_visual <= 20_000 and props["faces"] == n_visual
    assert props["source_faces"] == n_faces
    assert props["faces_decimated"] <= 1000
    assert props["self_check"]["ok"]
    cut = np.pi * 0.4**2 * (3 - 0.4) / 3  # the unit sphere's cap below z = -0.6
    solid = (4 / 3 * np.pi - cut) * 0.04 * 0.03 * 0.05
    assert props["volume"] == pytest.approx(solid, rel=0.03)


def test_props_report_the_collision_fidelity(tmp_path):
    """A box is its own hull: exact; the entry says which bound it was held to."""
    cfg = dataclasses.replace(CHEAP, objects=("box",))
    (src,) = list_sources(cfg, REPO)
    props = decompose_object(src, cfg, tmp_path)
    fid = props["fidelity"]
    assert fid["within"] is True and fid["rounds"] == 0 and fid["threshold"] == cfg.threshold
    assert 0 <= fid["p50_mm"] <= fid["p95_mm"] <= fid["max_mm"] < 0.1
    for way in ("extra_mm", "missing_mm"):
        assert set(fid[way]) == {"p50", "p95", "max"} and fid[way]["max"] <= fid["max_mm"]
    assert props["coacd"]["hull_cap"] == cfg.hull_cap
