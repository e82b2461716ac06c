"""The stage with the conditions: the grid's outputs unchanged, the condition rollouts, tables
and figures, the heavy scene, the noise's scale, one shard or two alike."""

import csv
import io
import json

import pytest

from pipeline.artifacts import read_manifest
from stages.evaluate.stage import Evaluate
from tests.stages.train.upstream import evaluate_sections as sections
from tests.stages.train.upstream import run

pytestmark = pytest.mark.slow

GRID = {
    "methods": ["closed_loop", "no_shear"],
    "episodes_per_cell": 2,
    "max_time": 0.2,
    "mcap_methods": ["closed_loop"],
    "split": "test",
    "heavy_methods": [],
    "noise_methods": [],
}
CONDITIONS = {
    **GRID,
    "mass_scales": [1.0, 3.0],
    "heavy_methods": ["closed_loop", "no_shear"],
    "heavy_episodes_per_cell": 1,
    "tactile_noise": [0.0, 0.2],
    "noise_methods": ["closed_loop"],
    "noise_episodes_per_cell": 1,
}


def _rows(path):
    return list(csv.DictReader(io.StringIO(path.read_text())))


def _stage_metrics(root, n):
    manifests = [read_manifest(root / f"shard-{k:05d}") for k in range(n)]
    return Evaluate().metrics([m["summary"] for m in manifests])


def test_conditions_leave_the_grid_as_it_was_and_add_their_rollouts(trained):
    shard = trained / "evaluate" / "shard-00000"
    run("evaluate", trained, sections(evaluate=GRID))
    before = {
        f: (shard / f).read_bytes() for f in ("rollouts.csv", "plots/success.csv", "metrics.json")
    }
    mcap = {p.name: p.read_bytes() for p in (shard / "mcap").glob("*.mcap")}
    grid_metrics = json.loads(before["metrics.json"])
    run("evaluate", trained, sections(evaluate=CONDITIONS))
    assert (shard / "rollouts.csv").read_bytes() == before["rollouts.csv"]
    assert (shard / "plots/success.csv").read_bytes() == before["plots/success.csv"]
    assert {p.name: p.read_bytes() for p in (shard / "mcap").glob("*.mcap")} == mcap
    metrics = json.loads((shard / "metrics.json").read_text())
    assert {k: v for k, v in metrics.items() if k != "conditions"} == {
        k: v for k, v in grid_metrics.items() if k != "conditions"
    }
    rows = _rows(shard / "conditions.csv")
    kinds = sorted({(r["method"], r["mass_scale"], r["tactile_noise"]) for r in rows})
    assert kinds == [
        ("closed_loop", "1.0", "0.2"),
        ("closed_loop", "3.0", "0.0"),
        ("no_shear", "3.0", "0.0"),
    ]
    assert len(rows) == 3 * 6 and all(r["episode"] == "0" for r in rows)
    grid = {
        (r["method"], r["friction"], r["bin"], r["episode"]): r
        for r in _rows(shard / "rollouts.csv")
    }
    for r in rows:  # the grid's task: object, distance bin, goal distance
        g = grid[(r["method"], r["friction"], r["bin"], r["episode"])]
        assert (r["object_id"], r["distance_bin"], r["goal_distance"]) == (
            g["object_id"],
            g["distance_bin"],
            g["goal_distance"],
        )
    heavy = metrics["conditions"]["heavy"]
    obj = grid_metrics["objects"][0]
    assert heavy["closed_loop"][f"{obj} x3"]["episodes"] == 6
    assert heavy["closed_loop"][obj]["episodes"] == 6  # the grid's rollouts of the same tasks
    assert metrics["conditions"]["tactile_noise"]["closed_loop"]["sigma"]["0"]["episodes"] == 6
    table = (shard / "table.md").read_text()
    assert "Success [%] per object and heavy variant (x3):" in table
    assert "| Method | sigma 0 | sigma 0.2 |" in table
    plot = _rows(shard / "plots" / "tactile_noise.csv")
    assert [r["sigma"] for r in plot] == ["0.0", "0.2"] and set(plot[0]) == {"sigma", "closed_loop"}
    # one shard or two: the same figures
    one = _stage_metrics(trained / "evaluate", 1)
    run("evaluate", trained, sections(evaluate={**CONDITIONS, "num_shards": 2}))
    two = _stage_metrics(trained / "evaluate", 2)
    assert one == two and one["heavy"]["no_shear"]["all x3"] is not None
    assert set(one["tactile_noise"]["closed_loop"]) == {"0", "0.2"}


def test_the_heavy_scene_has_three_times_the_mass_and_the_noise_the_tafonets_scale(trained):
    from pipeline.config import build_config
    from stages.contacts.config import ContactsConfig
    from stages.decompose.reader import object_dirs
    from stages.evaluate import conditions, episode
    from stages.policies import load_model
    from stages.synthesize.config import SynthesizeConfig
    from stages.train.reader import model_dirs
    from tests.stages.train.upstream import SECTIONS

    contacts = build_config(ContactsConfig, SECTIONS["contacts"], "contacts")
    synth = build_config(SynthesizeConfig, SECTIONS["synthesize"], "synthesize")
    xml = str(object_dirs(sorted((trained / "decompose").glob("shard-*")))["box"] / "object.xml")
    args = (contacts, xml, 0.8, synth.fps, synth.contact_tolerance)
    light, heavy = episode._simulation(*args, 1.0), episode._simulation(*args, 3.0)
    body = light.scene.object_body_id
    assert heavy.model.body_mass[body] == pytest.approx(3 * light.model.body_mass[body])
    assert heavy.model.body_inertia[body] == pytest.approx(3 * light.model.body_inertia[body])
    assert (heavy.model.geom_size == light.model.geom_size).all()
    tafonet = load_model(model_dirs(sorted((trained / "train").glob("shard-*")))["tafonet"])
    scales = conditions.tactile_scales(tafonet)
    assert scales.force.tolist() == tafonet.force_norm.std.tolist()
    assert scales.tactile.tolist() == tafonet.tactile_norm.std[:3].tolist()
    no_shear = load_model(
        model_dirs(sorted((trained / "train").glob("shard-*")))["tafonet_no_shear"]
    )
    with pytest.raises(ValueError, match=r"lacks tactile channels \[1, 2\]"):
        conditions.tactile_scales(no_shear)


def test_only_the_noisy_rollouts_plan_through_the_noise(trained, monkeypatch):
    from stages.evaluate import conditions

    made = []
    real = conditions.NoisyTactile.__init__

    def spy(self, planner, sigma, scales, rng):
        made.append((type(planner).__name__, sigma))
        real(self, planner, sigma, scales, rng)

    monkeypatch.setattr(conditions.NoisyTactile, "__init__", spy)
    cfg = {**CONDITIONS, "heavy_methods": [], "tactile_noise": [0.0, 0.05, 0.2]}
    run("evaluate", trained, sections(evaluate=cfg))
    assert sorted(made) == sorted([("_DexMovePlanner", 0.05)] * 6 + [("_DexMovePlanner", 0.2)] * 6)
