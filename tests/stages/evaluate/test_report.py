"""The issue's targets as the evaluation checks them on measured rates."""

import numpy as np
import pytest

from stages.evaluate.report import aggregate


def _records(method, rate_a, rate_b, n=10):
    out = []
    for fric, rate in (("A", rate_a), ("B", rate_b)):
        for j in range(n):
            out.append(
                {
                    "method": method,
                    "friction": fric,
                    "bin": 0,
                    "success": j < round(rate * n),
                    "completion_time": 1.0,
                    "position_error": 0.01,
                    "yaw_error": 5.0,
                    "plan_ms": [10.0],
                }
            )
    return out


def test_friction_gap_counts_either_way_and_baselines_need_35_points():
    edges = (0.0, 30.0)
    # B better than A by 20 points is as far from "within 10 points" as B worse by 20
    for a, b in ((0.5, 0.7), (0.7, 0.5)):
        recs = _records("closed_loop", a, b) + _records("wrist_only", 0.1, 0.1)
        t = aggregate(recs, ["closed_loop", "wrist_only"], edges)["targets"]
        assert t["friction_B_within_10_points"] is False
        assert t["35_points_above_wrist_only"] is True  # 60 % vs 10 %
        assert t["closed_loop_at_least_80pct"] is False
    recs = _records("closed_loop", 0.8, 0.9) + _records("wrist_only", 0.6, 0.6)
    t = aggregate(recs, ["closed_loop", "wrist_only"], edges)["targets"]
    assert t["friction_B_within_10_points"] is True
    assert t["closed_loop_at_least_80pct"] is True
    assert t["35_points_above_wrist_only"] is False  # 85 % vs 60 %
    assert t["replan_10hz_one_core"] is True


def test_success_interval_is_wilsons_and_shown_in_the_table():
    from stages.evaluate.report import markdown_table, wilson_interval

    # textbook values: 24 of 48 -> 36.4 % to 63.6 %; 0 of 10 -> 0 to 27.8 %
    lo, hi = wilson_interval(24, 48)
    assert abs(lo - 0.3640) < 1e-3 and abs(hi - 0.6360) < 1e-3
    lo, hi = wilson_interval(0, 10)
    assert lo == 0.0 and abs(hi - 0.2775) < 1e-3
    assert wilson_interval(0, 0) is None
    # the interval narrows with more rollouts at the same rate
    few, many = wilson_interval(5, 10), wilson_interval(50, 100)
    assert few[1] - few[0] > many[1] - many[0]
    metrics = aggregate(_records("closed_loop", 0.5, 0.7), ["closed_loop"], (0.0, 30.0))
    ci = metrics["methods"]["closed_loop"]["success_ci95"]
    assert ci == [round(x, 4) for x in wilson_interval(12, 20)]
    assert ci[0] < 0.6 < ci[1]
    table = markdown_table(metrics, (0.0, 30.0))
    assert "| 95 % CI |" in table.splitlines()[0]
    assert f"| 60 | {100 * ci[0]:.0f}-{100 * ci[1]:.0f} |" in table


def test_table_reports_the_mean_largest_tilt_of_successful_rollouts():
    from stages.evaluate.report import markdown_table

    recs = _records("closed_loop", 0.5, 0.5)
    for r in recs:  # successes tilt 4 deg (A) and 8 deg (B); failures 40 deg, not counted
        r["max_tilt"] = (4.0 if r["friction"] == "A" else 8.0) if r["success"] else 40.0
    metrics = aggregate(recs, ["closed_loop"], (0.0, 30.0))
    assert metrics["methods"]["closed_loop"]["max_tilt_deg_success"] == 6.0
    head, _, row = markdown_table(metrics, (0.0, 30.0)).splitlines()[:3]
    cols = [c.strip() for c in head.strip("|").split("|")]
    vals = [c.strip() for c in row.strip("|").split("|")]
    assert vals[cols.index("Tilt [deg]")] == "6.0"
    # records without the diagnostic (older rollouts) leave the column empty
    old = aggregate(_records("closed_loop", 0.5, 0.5), ["closed_loop"], (0.0, 30.0))
    assert old["methods"]["closed_loop"]["max_tilt_deg_success"] is None


def _grid_records():
    """closed_loop: object a always succeeds (time 2 s near, 4 s far), object b never."""
    out = []
    for obj in ("a", "b"):
        for d in (0, 1):
            for j in range(4):
                out.append(
                    {
                        "method": "closed_loop",
                        "friction": "A" if j % 2 else "B",
                        "bin": 0,
                        "object_id": obj,
                        "distance_bin": d,
                        "success": obj == "a",
                        "completion_time": 2.0 + 2.0 * d + 0.1 * j,
                        "position_error": 0.01,
                        "yaw_error": 5.0,
                    }
                )
    return out


def test_distance_and_object_tables_carry_counts_and_intervals():
    from stages.evaluate.report import markdown_table, mean_interval, wilson_interval

    metrics = aggregate(_grid_records(), ["closed_loop"], (0.0, 30.0), (0.0, 0.15, 0.3, 0.45))
    m = metrics["methods"]["closed_loop"]
    assert m["objects"]["a"]["episodes"] == 8 and m["objects"]["a"]["success_rate"] == 1.0
    assert m["objects"]["b"]["success_ci95"] == [round(x, 4) for x in wilson_interval(0, 8)]
    near, far, empty = (m["distance"][k] for k in ("0-15 cm", "15-30 cm", "30-45 cm"))
    assert near["successes"] == 4 and near["episodes"] == 8  # only a's successes are timed
    assert near["completion_time_s"] == pytest.approx(2.15)
    assert far["completion_time_s"] == pytest.approx(4.15)
    lo, hi = far["completion_time_ci95"]
    assert lo < 4.15 < hi and (lo, hi) == pytest.approx(
        mean_interval([4.0, 4.1, 4.2, 4.3]), abs=1e-4
    )
    assert empty["episodes"] == 0 and empty["completion_time_s"] is None
    # t interval, textbook: mean 2, sd 1, n 4 -> 2 +- 3.182 * 0.5
    assert mean_interval([1.0, 2.0, 2.0, 3.0]) == pytest.approx(
        (
            2 - 3.182 * np.std([1, 2, 2, 3], ddof=1) / 2,
            2 + 3.182 * np.std([1, 2, 2, 3], ddof=1) / 2,
        ),
        abs=1e-3,
    )
    assert mean_interval([1.0]) is None
    table = markdown_table(metrics, (0.0, 30.0))
    assert "| Method | 0-15 cm | 15-30 cm | 30-45 cm |" in table
    assert "| closed_loop | 2.15 [" in table and "n=4/8" in table and "- n=0/0" in table
    assert "| Method | a | b |" in table and "| closed_loop | 100 [" in table
    assert "0 [0-32] n=8" in table  # b: 0 of 8, Wilson 0-32 %


def test_seed_spread_needs_three_seeds_of_one_grid_and_reports_mean_and_sd():
    from stages.evaluate.reader import Evaluation
    from stages.evaluate.seeds import seed_spread, spread_markdown

    def run(rate):
        recs = _records("closed_loop", rate, rate)
        for r in recs:
            r["object_id"], r["distance_bin"] = "a", 0
        return Evaluation(recs, ["closed_loop"], [0.0, 30.0], [0.0, 0.15], "test")

    runs = {"s0": run(0.5), "s1": run(0.7), "s2": run(0.9)}
    spread = seed_spread(runs)["methods"]["closed_loop"]["success_rate"]
    assert spread["n"] == 3 and spread["mean"] == pytest.approx(0.7)
    assert spread["std"] == pytest.approx(0.2) and (spread["min"], spread["max"]) == (0.5, 0.9)
    assert "| closed_loop | 70 ± 20 (n=3) |" in spread_markdown(seed_spread(runs))
    with pytest.raises(ValueError, match="needs >= 3 seeds"):
        seed_spread({"s0": runs["s0"], "s1": runs["s1"]})
    other = run(0.5)._replace(split="validation")
    with pytest.raises(ValueError, match="differ in methods, bins or split"):
        seed_spread({**runs, "s3": other})


def test_the_table_discloses_each_rows_placement_and_names_the_learned_headline():
    from stages.evaluate.methods import method_notes
    from stages.evaluate.report import markdown_table

    recs = _records("closed_loop", 0.5, 0.5) + _records("closed_loop+refine", 0.9, 0.9)
    metrics = aggregate(recs, ["closed_loop", "closed_loop+refine"], (0.0, 30.0))
    table = markdown_table(
        metrics, (0.0, 30.0), method_notes(["closed_loop", "closed_loop+refine"])
    )
    assert "- `closed_loop`: learned placement; the paper's chain" in table
    assert "- `closed_loop+refine`: refined placement; disclosed variant, not the headline" in table
    assert "the headline row is closed_loop" in table
    # the targets are the learned chain's, never the refined variant's
    assert metrics["targets"]["closed_loop_at_least_80pct"] is False
