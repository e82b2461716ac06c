"""The placement-quality evaluation (stages/evaluate/placement_quality.py)."""

import numpy as np
import pytest

from stages.evaluate.placement_quality import QualityThresholds, quality_summary


def _verdict(good=False, contact=False, clean=True, side=False, pads_on=0):
    return {
        "good": good,
        "contact": contact,
        "clean": clean,
        "right_side": side,
        "pads_on": pads_on,
        "pads": 5,
    }


def test_summary_counts_each_criterion_with_its_interval():
    verdicts = [
        _verdict(True, True, True, True, 3),
        _verdict(False, True, False, True, 2),
        _verdict(False, False, True, False, 0),
        _verdict(False, False, True, True, 0),
    ]
    s = quality_summary(verdicts)
    assert s["placements"] == 4
    assert [s[k]["count"] for k in ("good", "contact", "clean", "right_side")] == [1, 2, 3, 3]
    assert s["good"]["rate"] == 0.25
    lo, hi = s["good"]["ci95"]
    assert 0.0 < lo < 0.25 < hi < 1.0  # a Wilson interval around the rate
    assert s["pads_on_fraction"] == pytest.approx(5 / 20)
    assert quality_summary([])["good"]["count"] == 0


def test_thresholds_reject_nonsense():
    with pytest.raises(ValueError, match="surface"):
        QualityThresholds(surface=0.0)
    with pytest.raises(ValueError, match="min_pads"):
        QualityThresholds(min_pads=0)
    with pytest.raises(ValueError, match="alignment"):
        QualityThresholds(alignment=1.5)


@pytest.mark.slow
def test_verdict_tells_touching_hovering_penetrating_and_wrong_side(trained):
    """A recorded push configuration touches the object and is clean; moved 3 cm off it no pad
    is on the surface; moved 2 cm into it it penetrates; for the opposite goal it is on the
    wrong side."""
    from tests.stages.evaluate.test_placement import _scene, _shift_toward

    sim, _, hand = _scene(trained)
    th = QualityThresholds(surface=0.005, min_pads=1, penetration=0.005)
    d = sim._pose_hand(hand)
    tips = d.xpos[sim.scene.tip_body_ids, :2]
    nearest = tips[int(np.argmin(sim.tip_distances(d)))]
    centre = sim.scene.object_rest_pose[:2]
    push = (centre - nearest) / np.linalg.norm(centre - nearest)
    goal = np.array([*(centre + 0.1 * push), 0.0])
    v = _verdict_of(sim, hand, goal, th)
    assert v["contact"] and v["clean"] and v["right_side"] and v["good"]
    far = _verdict_of(sim, _shift_toward(sim, hand, -0.03), goal, th)
    assert far["pads_on"] == 0 and not far["contact"] and not far["good"]
    deep = _verdict_of(sim, _shift_toward(sim, hand, 0.02), goal, th)
    assert not deep["clean"] and deep["penetration"] > 0.005 and not deep["good"]
    back = _verdict_of(sim, hand, np.array([*(centre - 0.1 * push), 0.0]), th)
    assert not back["right_side"] and back["alignment"] < 0 and not back["good"]


def _verdict_of(sim, hand, goal, th):
    from stages.evaluate.placement_quality import placement_verdict

    return placement_verdict(sim, hand, goal, th)


@pytest.mark.slow
def test_sample_zero_is_closed_loops_placement_and_the_rollout_is_the_stages(trained):
    """The benchmark judges exactly what closed_loop rolls out: its sample 0 is the stage's
    placement of the task, and its rollout's outcome is the evaluate stage's row."""
    import csv

    from pipeline.runner import load_configs, load_upstream, stage_params_hash
    from stages.evaluate import episode as episodes
    from stages.evaluate.placement_quality import grid_tasks, sample_placements, task_placements
    from stages.relocation.geometry import goal_offset
    from tests.stages.train.upstream import evaluate_sections, run

    ev = {"methods": ["closed_loop"], "episodes_per_cell": 1, "max_time": 0.2, "split": "test"}
    secs = evaluate_sections(evaluate=ev)
    names = ["decompose", "contacts", "synthesize", "train", "evaluate"]
    configs = load_configs(secs, names)
    up = {
        n: load_upstream(n, configs[n], trained, stage_params_hash(n, configs)) for n in names[:4]
    }
    cfg = configs["evaluate"]
    items = grid_tasks(cfg, ["box"])
    assert len(items) == 2 * (len(cfg.yaw_bins) - 1)  # one per task: frictions x yaw bins
    assert {i.method for i in items} == {"closed_loop"}
    for it in items[:2]:
        ep = episodes.episode(it, cfg, up)
        offset = goal_offset(ep.task.start, ep.task.goal)[0].astype(np.float32)
        hands = sample_placements(ep.models["contact"], ep.cloud, offset, 3, ep.gen)
        again = episodes.episode(it, cfg, up)
        hand, _ = episodes.hand_and_planner("closed_loop", again, cfg, up)
        np.testing.assert_array_equal(hands[0], hand)
        assert not np.array_equal(hands[1], hands[0])  # further draws of the same stream
    th = QualityThresholds(min_pads=1)
    rows = [task_placements(it, cfg, up, 2, th, rollout=True) for it in items[:2]]
    assert all(len(r["learned"]) == 2 for r in rows)
    run("evaluate", trained, secs)
    table = (trained / "evaluate" / "shard-00000" / "rollouts.csv").read_text().splitlines()
    stage = {(r["friction"], r["bin"]): r for r in csv.DictReader(table)}
    for it, row in zip(items[:2], rows, strict=True):
        r = stage[(it.friction, str(it.bin))]
        assert (r["success"] == "True") == row["success"] and r["failure"] == row["failure"]


@pytest.mark.slow
def test_best_of_n_without_a_learned_score_is_a_one_line_error(trained):
    from tests.stages.train.upstream import evaluate_sections, run

    ev = {"methods": ["closed_loop"], "episodes_per_cell": 1, "split": "test", "contact_samples": 4}
    with pytest.raises(Exception, match="contact_samples=4 needs a contact policy trained with"):
        run("evaluate", trained, evaluate_sections(evaluate=ev))
