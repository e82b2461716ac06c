import contextlib
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from pipeline.config import ConfigError
from pipeline.registry import UpstreamView
from stages.policies import load_model
from stages.train.data import DataError
from stages.train.stage import train_model
from tests.stages.train.upstream import SECTIONS, run, sections

pytestmark = pytest.mark.slow


def _views(data: Path):
    from pipeline.runner import load_configs, load_upstream, stage_params_hash

    configs = load_configs(sections(), ["decompose", "contacts", "synthesize", "train"])
    views = {
        name: load_upstream(name, configs[name], data, stage_params_hash(name, configs))
        for name in ("decompose", "contacts", "synthesize")
    }
    return configs["train"], views


def _weights(path: Path) -> dict[str, torch.Tensor]:
    return load_model(path).state_dict()


def test_stage_writes_every_model_deterministically(upstream, tmp_path):
    secs = sections()
    for data in (tmp_path / "a", tmp_path / "b"):
        import shutil

        shutil.copytree(upstream, data, ignore=shutil.ignore_patterns(".cache"))
        run("train", data, secs)
    shard_a = tmp_path / "a" / "train" / "shard-00000"
    shard_b = tmp_path / "b" / "train" / "shard-00000"
    metrics = json.loads((shard_a / "metrics.json").read_text())
    assert sorted(metrics) == sorted(
        ["tafonet", "tafonet_no_cross", "tafonet_no_shear", "dexmove", "contact"]
    )
    for name in metrics:
        wa, wb = _weights(shard_a / "models" / name), _weights(shard_b / "models" / name)
        assert all(torch.equal(wa[k], wb[k]) for k in wa), name
        curve = (shard_a / "plots" / f"{name}_loss.csv").read_text().splitlines()
        assert curve[0] == "step,loss,lr" and len(curve) == 1 + 2  # 4 steps, a point per 2
    # normalization statistics travel with the model
    assert load_model(shard_a / "models" / "dexmove").history_norm.fitted.item()
    # no wall clock in the content: both runs give one artifact id; the time is in timings
    ma, mb = (json.loads((s / "manifest.json").read_text()) for s in (shard_a, shard_b))
    assert ma["artifact_id"] == mb["artifact_id"]
    assert "train_time_s" not in metrics["dexmove"]
    assert ma["timings"]["stage"]["train_time_s"]["dexmove"] > 0


def test_models_trained_side_by_side_equal_one_worker_runs(upstream, tmp_path):
    import shutil

    from pipeline.executors import LocalExecutor
    from pipeline.runner import RunSpec, run_stage
    from tests.stages.train.upstream import REPO

    secs = sections(train={"num_shards": 5})  # one model per shard
    reports = {}
    for workers in (1, 2):
        data = tmp_path / f"w{workers}"
        shutil.copytree(upstream, data, ignore=shutil.ignore_patterns(".cache"))
        with LocalExecutor(workers) if workers > 1 else contextlib.nullcontext() as ex:
            spec = RunSpec(stage="train", sections=secs, data_root=data, repo_root=REPO)
            reports[workers] = run_stage(spec, ex)
    starts = [json.loads((r.path / "events.jsonl").read_text().splitlines()[0]) for r in reports[2]]
    assert [e["workers"] for e in starts] == [1] * 5  # whole shards ran in the two workers
    assert [r.manifest["artifact_id"] for r in reports[2]] == [
        r.manifest["artifact_id"] for r in reports[1]
    ]


def test_resume_equals_uninterrupted(upstream, tmp_path):
    cfg, views = _views(upstream)
    cache = tmp_path / "cache"
    first = train_model("dexmove", cfg, views, tmp_path / "full", cache)
    assert first["resumed_from_step"] == 0
    # simulate a kill after the step-2 checkpoint: drop the final one
    (last,) = [p for p in cache.rglob("step_00000004")]
    import shutil

    shutil.rmtree(last)
    resumed = train_model("dexmove", cfg, views, tmp_path / "resumed", cache)
    assert resumed["resumed_from_step"] == 2 and resumed["steps"] == 4
    train_model("dexmove", cfg, views, tmp_path / "fresh", None)
    wa = _weights(tmp_path / "resumed" / "models" / "dexmove")
    wb = _weights(tmp_path / "fresh" / "models" / "dexmove")
    assert all(torch.equal(wa[k], wb[k]) for k in wa)


def test_heldout_objects_are_left_out_and_all_heldout_is_an_error(upstream, tmp_path):
    cfg, views = _views(upstream)
    from dataclasses import replace

    from stages.decompose.reader import SplitSection
    from stages.train.stage import model_arrays

    def split(validation, test):  # the decompose artifact's split (decompose.split)
        dec = views["decompose"]
        section = SplitSection(validation=validation, test=test)
        return {**views, "decompose": replace(dec, config=replace(dec.config, split=section))}

    n_all = len(model_arrays("tafonet", cfg, split((), ()))["goal"])
    # book: synthesized (box, the artifact's test object, is not: synthesize skips held-out ones)
    n_test = len(model_arrays("tafonet", cfg, split((), ("book",)))["goal"])
    n_val = len(model_arrays("tafonet", cfg, split(("book",), ()))["goal"])
    assert 0 < n_test == n_val < n_all  # a validation object is left out as a test one is
    with pytest.raises(DataError, match="held-out objects"):  # every object held out
        model_arrays("dexmove", cfg, split(("book",), ("box", "can_small")))


def test_bad_params_and_missing_upstream_are_clear_errors(tmp_path):
    with pytest.raises((ConfigError, ValueError), match="train.models"):
        run("train", tmp_path, sections(train={"models": ["tafonet", "nope"]}))
    bad = {"dexmove": {"object_frame": False, "wrist_rotation": "world"}}
    with pytest.raises((ConfigError, ValueError), match="wrist_rotation=world needs"):
        run("train", tmp_path, sections(train=bad))
    with pytest.raises(Exception, match="decompose|contacts|synthesize"):
        run("train", tmp_path / "empty", {k: v for k, v in SECTIONS.items()})


_ = UpstreamView


def test_contact_model_trains_on_every_push_config_unless_switched_off(upstream):
    import dataclasses

    from stages.train.stage import model_arrays

    cfg, views = _views(upstream)
    assert cfg.contact.all_push_configs
    every = model_arrays("contact", cfg, views)
    off = dataclasses.replace(cfg, contact=dataclasses.replace(cfg.contact, all_push_configs=False))
    synthesized = model_arrays("contact", off, views)
    n = len(synthesized["hand"])
    assert len(every["hand"]) > n
    for key, value in synthesized.items():
        np.testing.assert_array_equal(every[key][:n], value)
    # the afforded goals travel synthesize.distance
    dist = np.linalg.norm(every["goal"][n:, :2], axis=1)
    np.testing.assert_allclose(dist, views["synthesize"].config.distance, rtol=1e-5)


def test_resume_key_covers_the_demonstrations_and_frame(upstream):
    import dataclasses

    from stages.train.stage import _resume_key, build_model, train_config

    cfg, views = _views(upstream)

    def key(c):
        return _resume_key(
            "dexmove",
            build_model("dexmove", c, views["contacts"].config.hand),
            train_config("dexmove", c),
            views,
            c,
        )

    base = key(cfg)
    changes = (
        {"demos_per_object": 3},
        {"demo_max_time": 1.0},
        {"object_frame": False, "wrist_rotation": "euler"},
        {"wrist_rotation": "euler"},
        {"history_noise": 0.02},
    )
    for change in changes:
        other = dataclasses.replace(cfg, dexmove=dataclasses.replace(cfg.dexmove, **change))
        assert key(other) != base, change
    noisy = dataclasses.replace(cfg, dexmove=dataclasses.replace(cfg.dexmove, history_noise=0.02))
    assert build_model("dexmove", noisy, views["contacts"].config.hand).config.history_noise == 0.02
    # another model's section does not shape DexMove's arrays: its checkpoints stay valid
    other = dataclasses.replace(cfg, contact=dataclasses.replace(cfg.contact, anchor="none"))
    assert key(other) == base


def test_tafonet_resume_key_follows_the_demonstrations_not_dexmoves_network(upstream):
    import dataclasses

    from stages.train.stage import _resume_key, build_model, train_config

    cfg, views = _views(upstream)
    cfg = dataclasses.replace(
        cfg,
        dexmove=dataclasses.replace(cfg.dexmove, demos_per_object=2),
        tafonet=dataclasses.replace(cfg.tafonet, demos=True),
    )

    def key(c, name="tafonet"):
        return _resume_key(
            name,
            build_model(name, c, views["contacts"].config.hand),
            train_config(name, c),
            views,
            c,
        )

    base = key(cfg)
    # retuning DexMove-Policy's network or schedule keeps TaFo-Net's checkpoints ...
    for change in ({"steps": 7}, {"d_model": 24}, {"rotations": 2}, {"history_noise": 0.02}):
        other = dataclasses.replace(cfg, dexmove=dataclasses.replace(cfg.dexmove, **change))
        assert key(other) == base, change
        assert key(other, "dexmove") != key(cfg, "dexmove"), change
    # ... the demonstrations it trains on do not
    for change in ({"demos_per_object": 3}, {"demo_max_time": 1.0}, {"demo_fitted_every": 1}):
        other = dataclasses.replace(cfg, dexmove=dataclasses.replace(cfg.dexmove, **change))
        assert key(other) != base, change
    assert key(dataclasses.replace(cfg, seed=cfg.seed + 1)) != base
    off = dataclasses.replace(cfg, tafonet=dataclasses.replace(cfg.tafonet, demos=False))
    assert key(off) != base


def test_tafonet_trains_on_the_shared_demonstrations(upstream, tmp_path):
    import dataclasses

    from stages.train.demos import dexmove_demos
    from stages.train.stage import model_arrays

    cfg, views = _views(upstream)
    cfg = dataclasses.replace(
        cfg, dexmove=dataclasses.replace(cfg.dexmove, demos_per_object=1, demo_max_time=2.0)
    )
    off = dataclasses.replace(cfg, tafonet=dataclasses.replace(cfg.tafonet, demos=False))
    demo = dexmove_demos(cfg, views, tmp_path)
    assert demo.tried == 2 and len(list((tmp_path / "demos").glob("*.npz"))) == 1
    cached = dexmove_demos(cfg, views, tmp_path)  # read back, not rerun
    assert cached.tried == demo.tried and np.array_equal(cached.lengths, demo.lengths)
    for k, v in demo.frames.items():
        np.testing.assert_array_equal(cached.frames[k], v)
    assert len(demo.lengths) >= 1  # at least one kept demonstration
    n_on = len(model_arrays("tafonet", cfg, views, tmp_path)["goal"])
    n_off = len(model_arrays("tafonet", off, views, tmp_path)["goal"])
    assert n_on - n_off == int(np.sum(np.maximum(demo.lengths - 1, 0)))


def test_dagger_round_fine_tunes_after_the_first_training_and_resumes(upstream, tmp_path):
    import dataclasses
    import shutil

    cfg, views = _views(upstream)
    cache = tmp_path / "cache"
    plain = train_model("dexmove", cfg, views, tmp_path / "plain", cache)
    on = dataclasses.replace(
        cfg, dexmove=dataclasses.replace(cfg.dexmove, dagger_per_object=2, dagger_steps=2)
    )
    first = train_model("dexmove", on, views, tmp_path / "dagger", cache)
    # the first training is the plain one, reused from its checkpoint; then 2 more steps
    assert first["resumed_from_step"] == plain["steps"] == 4 and first["steps"] == 6
    assert first["dagger_rollouts"] == 0  # no pinchable object upstream: nothing to add
    assert first["dagger_kept"] == first["dagger_windows"] == 0
    curve = (tmp_path / "dagger" / "plots" / "dexmove_loss.csv").read_text().splitlines()
    assert len(curve) == 1 + 3  # 6 steps, a point per 2
    wa = _weights(tmp_path / "plain" / "models" / "dexmove")
    wb = _weights(tmp_path / "dagger" / "models" / "dexmove")
    assert any(not torch.equal(wa[k], wb[k]) for k in wa)  # fine-tuned
    (rolled,) = cache.rglob("dexmove.dagger-*.npz")
    (last,) = [p for p in cache.rglob("step_00000002") if ".dagger-" in str(p)]
    shutil.rmtree(last)  # a kill during the fine-tuning: it starts over from the first training
    again = train_model("dexmove", on, views, tmp_path / "again", cache)
    assert again["steps"] == 6 and rolled.exists()
    wc = _weights(tmp_path / "again" / "models" / "dexmove")
    assert all(torch.equal(wb[k], wc[k]) for k in wb)
    fresh = train_model("dexmove", on, views, tmp_path / "fresh", None)
    wd = _weights(tmp_path / "fresh" / "models" / "dexmove")
    assert fresh["steps"] == 6 and all(torch.equal(wb[k], wd[k]) for k in wb)


def test_dexmove_rotations_append_turned_copies_of_every_window(upstream):
    import dataclasses

    from stages.train.stage import model_arrays

    cfg, views = _views(upstream)
    one = model_arrays("dexmove", cfg, views)
    three = model_arrays(
        "dexmove",
        dataclasses.replace(cfg, dexmove=dataclasses.replace(cfg.dexmove, rotations=3)),
        views,
    )
    n = len(one["goal"])
    assert all(len(v) == 3 * n for v in three.values())
    for key, value in one.items():
        np.testing.assert_array_equal(three[key][:n], value)
    assert not np.allclose(three["goal"][n : 2 * n], one["goal"])  # turned, not copied
