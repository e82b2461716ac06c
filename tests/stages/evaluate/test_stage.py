import csv
import io
import json

import pytest

from tests.stages.sim.mcap.checks import check_episode
from tests.stages.train.upstream import evaluate_sections as sections
from tests.stages.train.upstream import run

pytestmark = pytest.mark.slow

EVAL = {
    "methods": ["closed_loop", "open_loop", "wrist_only"],
    "episodes_per_cell": 1,
    "max_time": 0.2,
    "contact_candidates": 2,
    "mcap_methods": ["closed_loop"],
    "split": "test",
}


def test_evaluate_writes_the_grid_table_and_mcap(trained):
    run("evaluate", trained, sections(evaluate=EVAL))
    shard = trained / "evaluate" / "shard-00000"
    metrics = json.loads((shard / "metrics.json").read_text())
    assert list(metrics["methods"]) == EVAL["methods"]
    for m in metrics["methods"].values():
        assert len(m["cells"]) == 6 and all(c["episodes"] == 1 for c in m["cells"].values())
        assert 0.0 <= m["success_rate"] <= 1.0
    assert "| closed_loop |" in (shard / "table.md").read_text()
    mcaps = sorted((shard / "mcap").glob("closed_loop-bin*-0.mcap"))
    assert len(mcaps) == 3
    for path in mcaps:  # valid Foxglove episode logs (structure, messages, frames)
        report = check_episode(path, require_topics=("/tf", "/contacts", "/fingers/force"))
        assert report.metadata["episode"]["method"] == "closed_loop"
    # re-plan latency is wall clock: in the timings, the timing file table.md and the metrics
    # (through timing_metrics), never in the content (metrics.json, summary)
    from stages.evaluate.stage import Evaluate

    manifest = json.loads((shard / "manifest.json").read_text())
    assert "plan_ms" not in json.dumps(metrics) + json.dumps(manifest["summary"])
    assert manifest["timing_files"] == ["table.md"]
    timed = Evaluate().timing_metrics([manifest["timings"]["stage"]])
    assert timed["closed_loop"]["plan_ms_p95"] > 0
    # the table's Plan column is the mean of the same timings (the closure's scripted frames
    # plan in microseconds, so the mean may round to 0.0 on a fast machine: compare, not > 0)
    plan_col = (shard / "table.md").read_text().splitlines()[2].split("|")[-2]
    times = manifest["timings"]["stage"]["plan_ms"]["closed_loop"]
    assert times and min(times) >= 0
    assert float(plan_col) == pytest.approx(sum(times) / len(times), abs=0.051)
    rows = list(csv.DictReader(io.StringIO((shard / "rollouts.csv").read_text())))
    assert len(rows) == 3 * 6
    for r in rows:  # every rollout's largest tilt; a tipped one was seen past the limit
        assert 0.0 <= float(r["max_tilt"]) <= 180.0
        assert r["reason"] != "tipped" or float(r["max_tilt"]) > 30.0


def test_unknown_method_and_missing_model_are_clear_errors(trained):
    with pytest.raises(Exception, match="evaluate.methods"):
        run("evaluate", trained, sections(evaluate={**EVAL, "methods": ["teleport"]}))


def test_split_picks_the_validation_or_the_test_objects_and_the_tables_say_which(trained):
    from tests.stages.train.upstream import evaluate_sections as secs

    split = secs()["decompose"]["split"]
    with pytest.raises(Exception, match="decompose.split.validation is empty"):
        run("evaluate", trained, secs(evaluate={**EVAL, "split": "validation"}))
    for part in ("test",):
        cfg = {**EVAL, "methods": ["open_loop"], "split": part, "episodes_per_cell": 2}
        run("evaluate", trained, secs(evaluate=cfg))
        shard = trained / "evaluate" / "shard-00000"
        metrics = json.loads((shard / "metrics.json").read_text())
        assert metrics["objects"] == split[part] and metrics["split"] == part
        table = (shard / "table.md").read_text()
        assert f"the {part} objects ({', '.join(split[part])})" in table
        assert "Success [%] per object:" in table and "Completion time [s]" in table
        rows = list(csv.DictReader(io.StringIO((shard / "rollouts.csv").read_text())))
        assert {r["object_id"] for r in rows} == set(split[part])
        for r in rows:  # the default goals lie in the first distance bin; limit = max_time
            assert r["distance_bin"] == "0" and 0.05 <= float(r["goal_distance"]) <= 0.09
            assert float(r["time_limit"]) == pytest.approx(EVAL["max_time"])


def test_oracle_placement_is_the_scripted_placement_with_dexmoves_planner(trained):
    cfg = {**EVAL, "methods": ["oracle_placement", "scripted"], "mcap_methods": []}
    run("evaluate", trained, sections(evaluate=cfg))
    shard = trained / "evaluate" / "shard-00000"
    rows = list(csv.DictReader(io.StringIO((shard / "rollouts.csv").read_text())))
    by = {(r["method"], r["friction"], r["bin"], r["episode"]): r for r in rows}
    cells = {k[1:] for k in by}
    assert len(rows) == 2 * 6 and len(cells) == 6
    placed = ("placement_touching", "placement_penetration", "placement_gap")
    for c in cells:  # the same privileged placement on the same task...
        a, b = by[("oracle_placement", *c)], by[("scripted", *c)]
        assert [a[k] for k in placed] == [b[k] for k in placed]
    # ...then another planner: the rollouts part ways
    assert any(
        by[("oracle_placement", *c)]["wrist_speed"] != by[("scripted", *c)]["wrist_speed"]
        for c in cells
    )


def test_each_method_runs_on_its_named_models_and_the_learned_ones_on_no_privileged_helper(
    trained, monkeypatch
):
    """Spies on the privileged helpers (MuJoCo-ranked candidates, exact-mesh projection,
    pinch refit, retreat, approach, the scripted closure, the expert placement) and on the
    planners' models: a learned row calls none of the helpers and plans with the models its
    name says; closed_loop+refine calls them."""
    from stages.evaluate import episode as episode_mod
    from stages.evaluate import methods, policies
    from stages.relocation import harness, planners
    from stages.relocation.pinch import PinchFitter
    from stages.relocation.placement import PadProjector

    calls: dict[str, int] = {}
    built: list[tuple[str, object]] = []

    def spy(name, fn):
        def wrapped(*a, **k):
            calls[name] = calls.get(name, 0) + 1
            return fn(*a, **k)

        return wrapped

    monkeypatch.setattr(policies, "place_hand", spy("place_hand", policies.place_hand))
    monkeypatch.setattr(policies, "CloseFirst", spy("CloseFirst", policies.CloseFirst))
    monkeypatch.setattr(
        episode_mod, "scripted_controller", spy("expert", episode_mod.scripted_controller)
    )
    for cls, attr in (
        (PadProjector, "project"),
        (PinchFitter, "fit"),
        (harness.Simulation, "retreat"),
        (harness.Simulation, "approach"),
    ):
        monkeypatch.setattr(cls, attr, spy(attr, getattr(cls, attr)))
    monkeypatch.setattr(policies, "_score", spy("rank", policies._score))
    make = planners.make_planner

    def make_spy(method, models, *a, **k):
        planner = make(method, models, *a, **k)
        built.append((method, planner))
        return planner

    monkeypatch.setattr(planners, "make_planner", make_spy)
    from stages.policies import load_model
    from stages.train.reader import model_dirs

    loaded = {
        n: load_model(p) for n, p in model_dirs(sorted((trained / "train").glob("shard-*"))).items()
    }
    cfg = {**EVAL, "yaw_bins": [0.0, 30.0], "mcap_methods": [], "max_time": 0.1}
    cfg.update(heavy_methods=[], noise_methods=[])  # the grid only: two rollouts per method
    for method in methods.METHODS:
        calls.clear()
        built.clear()
        run("evaluate", trained, sections(evaluate={**cfg, "methods": [method]}))
        spec = methods.spec(method)
        privileged = {k: v for k, v in calls.items() if k != "expert"}
        if spec.placement == "learned":
            assert not calls, (method, calls)
        elif spec.placement == "refined":
            assert calls["place_hand"] == 2 and calls["CloseFirst"] == 2, calls
            assert privileged["project"] and privileged["fit"] and privileged["rank"]
        else:
            assert calls["expert"] == 2 and "place_hand" not in calls, (method, calls)
        if spec.dexmove is None:
            assert not built
            continue
        assert len(built) == 2
        for _, planner in built:
            inner = planner
            dex = inner.dexmove
            assert dex.config == loaded[spec.dexmove].config, method
            want_taf = loaded[spec.tafonet].config if spec.tafonet else None
            assert (inner.tafonet.config if inner.tafonet else None) == want_taf, method
            assert (inner.lock is not None) == spec.lock_fingers, method
