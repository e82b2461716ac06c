"""The issue's targets as the evaluation checks them on measured rates."""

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
