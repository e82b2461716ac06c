"""The planner input-sensitivity benchmark (benchmarks/planner_inputs.py, its measures
benchmarks/planner_measures.py) on tiny models."""

import numpy as np
import pytest

from benchmarks.planner_inputs import record_inputs
from benchmarks.planner_measures import (
    chunk_change,
    chunks,
    derangement,
    force_persistence,
    forecast_gaps,
    forecasts,
    perturbations,
    sensitivity,
)


def test_derangement_pairs_every_sample_with_another_one():
    rng = np.random.default_rng(0)
    for n in (2, 3, 5, 17, 200):
        p = derangement(n, rng)
        assert sorted(p) == list(range(n)) and not np.any(p == np.arange(n)), n
    with pytest.raises(ValueError, match=">= 2 samples"):
        derangement(1, rng)


def test_chunk_change_is_zero_for_the_same_chunk_and_one_for_another_sample():
    rng = np.random.default_rng(1)
    base = rng.normal(size=(50, 4, 2 + 6))
    perm = derangement(50, rng)
    same = chunk_change(base, base.copy(), perm, n_joints=2)
    assert same["ratio"] == 0 and same["joints_rms"] == 0 and same["end_wrist_mm"] == 0
    swapped = chunk_change(base, base[perm], perm, n_joints=2)
    for k in ("ratio", "joints_ratio", "wrist_pos_ratio", "wrist_rot_ratio"):
        assert swapped[k] == pytest.approx(1.0), k
    moved = base.copy()
    moved[..., 2] += 0.001  # the wrist 1 mm along x, every frame: nothing else changes
    shift = chunk_change(base, moved, perm, n_joints=2)
    assert shift["wrist_pos_rms"] == pytest.approx(1.0) and shift["end_wrist_mm"] == pytest.approx(
        1.0
    )
    assert shift["joints_ratio"] == 0 and shift["wrist_rot_ratio"] == 0 and 0 < shift["ratio"] < 1


def test_forecast_gaps_measure_each_variant_against_the_full_model_and_the_history():
    rng = np.random.default_rng(2)
    full = rng.uniform(0, 1e-3, size=(40, 3, 5))
    perm = derangement(40, rng)
    forces = rng.uniform(0, 1e-3, size=(40, 4, 5))
    held = np.repeat(forces[:, -1:], 3, axis=1)
    gaps = forecast_gaps({"tafonet": full, "other": full[perm], "persist": held}, forces, perm)
    assert gaps["tafonet"]["gap_ratio"] == 0 and gaps["other"]["gap_ratio"] == pytest.approx(1.0)
    assert gaps["persist"]["persistence_r2"] == pytest.approx(1.0)
    assert gaps["last measured force, held"]["gap_rms"] == pytest.approx(gaps["persist"]["gap_rms"])
    assert gaps["tafonet"]["persistence_r2"] < 0.5  # unrelated to the history


def test_force_persistence_is_one_for_held_forces_and_falls_with_the_horizon():
    held = np.repeat(np.arange(1.0, 4.0), 5)[:, None] * np.ones((1, 5))  # 3 episodes, constant
    assert force_persistence(held, [5, 5, 5], 3) == pytest.approx([1.0, 1.0, 1.0])
    walk = np.cumsum(np.random.default_rng(3).normal(size=(400, 5)), axis=0)
    r2 = force_persistence(walk, [100, 100, 100, 100], 4)
    assert all(a > b for a, b in zip(r2, r2[1:], strict=False)) and r2[0] < 1.0
    # the horizon clamps to the episode's last frame (as the training windows): a step at
    # its last frame is seen by every k
    step = np.zeros((4, 1))
    step[-1] = 1.0
    assert force_persistence(step, [4], 2)[0] < 1.0


@pytest.mark.slow
def test_recorded_inputs_reproduce_the_planner_and_ablated_models_ignore_what_they_lack(trained):
    """The recorded inputs are the planner's own (re-sampling them gives its chunks, and the
    recorded desired forces are TaFo-Net's forecasts); a model trained without desired
    forces is exactly insensitive to them, one without tactile input to the force history
    too, while the goal moves every model's chunk."""
    from pipeline.runner import load_configs, load_upstream, stage_params_hash
    from stages.evaluate import episode as episodes
    from stages.evaluate.placement_quality import grid_tasks
    from stages.train.reader import model_dirs
    from tests.stages.train.upstream import evaluate_sections

    ev = {
        "methods": ["oracle_placement"],
        "episodes_per_cell": 1,
        "max_time": 0.3,
        "temperature": 0.0,
    }
    secs = evaluate_sections(evaluate={**ev, "split": "test"})
    names = ["decompose", "contacts", "synthesize", "train", "evaluate"]
    configs = load_configs(secs, names)
    up = {
        n: load_upstream(n, configs[n], trained, stage_params_hash(n, configs)) for n in names[:4]
    }
    cfg = configs["evaluate"]
    items = grid_tasks(cfg, ["box"])[:2]
    inputs, outcomes = record_inputs(items, cfg, up, "oracle_placement", mass_scale=3.0)
    n = len(inputs["goal"])
    assert n == sum(o["calls"] for o in outcomes) and n >= 2
    dirs = model_dirs(up["train"].shard_dirs)
    models = episodes._models(tuple((k, str(v)) for k, v in sorted(dirs.items())))
    dex = models["dexmove"]
    again = chunks(dex, inputs, cfg.temperature, seed=0)
    J = dex.config.n_joints
    np.testing.assert_allclose(
        again[..., :J] + inputs["joints"][:, -1:], inputs["out_joints"], atol=1e-5
    )
    np.testing.assert_allclose(
        again[..., J : J + 3] + inputs["wrist"][:, -1:, :3], inputs["out_wrist"][..., :3], atol=1e-5
    )
    pred = forecasts({k: models[k] for k in ("tafonet", "tafonet_no_shear")}, inputs)
    np.testing.assert_allclose(pred["tafonet"], inputs["desired_forces"], atol=1e-6)
    rng = np.random.default_rng(0)
    perm = derangement(n, rng)
    rows = perturbations(
        inputs, perm, rng, 1e-3, (0.005, 0.05), {"no_shear": pred["tafonet_no_shear"]}
    )
    assert np.array_equal(
        rows["desired forces of no_shear"]["desired_forces"], pred["tafonet_no_shear"]
    )
    assert not np.any(rows["measured forces zeroed"]["forces"])
    assert np.array_equal(rows["measured forces zeroed"]["contacts"], inputs["contacts"])
    desired = [k for k in rows if k.startswith("desired forces")]
    tactile = ["measured forces zeroed", "contacts and forces zeroed"]
    for name, ignored in (
        ("dexmove_no_force", desired),
        ("dexmove_no_tactile", desired + tactile),
    ):
        table = sensitivity(models[name], inputs, rows, perm, temperature=1.0, seed=3)
        for k in ignored:
            assert table[k]["ratio"] == 0.0, (name, k)
        assert table["goal of another sample (control)"]["ratio"] > 0, name
        assert table["another sampler seed (control)"]["ratio"] > 0, name  # noise, seed 4
    # a design experiment's planner on the same tasks: another DexMove-Policy, no TaFo-Net
    swapped, _ = record_inputs(
        items, cfg, up, "oracle_placement", 3.0, dexmove="dexmove_no_force", tafonet="zero"
    )
    assert not np.any(swapped["desired_forces"]) and "tactile" not in swapped
    nf = chunks(models["dexmove_no_force"], swapped, cfg.temperature, seed=0)
    np.testing.assert_allclose(
        nf[..., :J] + swapped["joints"][:, -1:], swapped["out_joints"], atol=1e-5
    )
    full = sensitivity(
        dex, inputs, rows, perm, 0.0, 0, {"dexmove_no_force": models["dexmove_no_force"]}
    )
    assert "another sampler seed (control)" not in full  # deterministic at temperature 0
    assert full["model dexmove_no_force (same inputs)"]["ratio"] > 0
    assert full["desired forces zeroed"]["ratio"] > 0  # the full model reads them


def test_paired_outcomes_count_the_discordant_tasks_per_condition():
    from benchmarks.planner_measures import paired_outcomes

    def row(method, ep, ok, mass="1.0"):
        return {
            "method": method,
            "object_id": "bowl",
            "friction": "A",
            "bin": "0",
            "episode": str(ep),
            "mass_scale": mass,
            "success": str(ok),
        }

    rows = [row("ref", j, j < 6) for j in range(10)] + [row("abl", j, j < 3) for j in range(10)]
    rows += [row("abl", 0, False, mass="3.0")]  # another task: never paired with the grid's
    p = paired_outcomes(rows, "ref")
    assert p["ref"] == {
        "successes": 6,
        "rollouts": 10,
        "only_reference": 0,
        "only_method": 0,
        "mcnemar_p": 1.0,
    }
    assert p["abl"]["rollouts"] == 10 and p["abl"]["successes"] == 3
    assert (p["abl"]["only_reference"], p["abl"]["only_method"]) == (3, 0)
    assert p["abl"]["mcnemar_p"] == pytest.approx(0.25)  # 2 * 0.5**3
    with pytest.raises(KeyError, match="no rollouts of the reference 'none'"):
        paired_outcomes(rows, "none")


def test_bad_arguments_are_one_line_errors(tmp_path, capsys):
    from benchmarks.planner_inputs import main

    for argv, says in (
        (["--method", "scripted"], "does not re-plan with DexMove-Policy"),
        (["--method", "open_loop"], "does not re-plan with DexMove-Policy"),
        (["--method", "teleport"], "is no method"),
        (["--tasks", "-1"], "--tasks must be >= 0"),
    ):
        assert main(["--data", str(tmp_path), *argv]) == 2, argv
        err = capsys.readouterr().err.strip()
        assert says in err and len(err.splitlines()) == 1, (argv, err)
    rows = tmp_path / "r.csv"
    rows.write_text("method,object_id,friction,bin,episode,success\nx,bowl,A,0,0,True\n")
    assert main(["--paired", str(rows), "--reference", "oracle_placement"]) == 2
    assert "no rollouts of the reference 'oracle_placement'" in capsys.readouterr().err
    assert main(["--paired", str(rows), "--reference", "x"]) == 0
    assert "| mass x1.0, noise 0.0 | x | 1 / 1" in capsys.readouterr().out
