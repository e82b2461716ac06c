"""Tests of the training loop: LR schedules, determinism, resume equals an uninterrupted run."""

import pytest
import torch

from stages.policies import (
    CheckpointError,
    ContactPolicy,
    DexMovePolicy,
    PolicyConfigError,
    PolicyError,
)
from stages.policies.training import ArrayDataset, TrainConfig, Trainer, lr_at
from tests.stages.policies.synthetic import (
    contact_arrays,
    dexmove_arrays,
    tiny_contact_config,
    tiny_dexmove_config,
)

ARRAYS = contact_arrays(64, tiny_contact_config(), seed=0)


def trainer(root=None, **kw):
    model = ContactPolicy(tiny_contact_config())
    model.fit_normalization(ARRAYS)
    base = dict(steps=8, batch_size=16, lr=1e-3, warmup_steps=2, seed=0)
    return Trainer(model, ARRAYS, TrainConfig(**{**base, **kw}), checkpoint_root=root)


def params(t):
    return [p.detach().clone() for p in t.model.parameters()]


def test_lr_schedules():
    c = TrainConfig(steps=12, lr=1.0, warmup_steps=2, schedule="cosine", min_lr_ratio=0.1)
    assert [lr_at(c, s) for s in (0, 1)] == [0.5, 1.0]
    assert lr_at(c, 2) == pytest.approx(1.0)
    assert lr_at(c, 7) == pytest.approx(0.55)
    assert lr_at(c, 12) == pytest.approx(0.1)
    k = TrainConfig(steps=12, lr=0.3, schedule="constant")
    assert {lr_at(k, s) for s in range(12)} == {0.3}


def test_training_is_deterministic_given_the_seed():
    a, b, c = trainer(), trainer(), trainer(seed=1)
    la, lb, lc = a.run().losses, b.run().losses, c.run().losses
    assert la == lb and la != lc
    assert all(torch.equal(x, y) for x, y in zip(params(a), params(b), strict=True))


def test_resume_reproduces_the_uninterrupted_run(tmp_path):
    full = trainer()
    full_result = full.run()
    first = trainer(tmp_path, checkpoint_every=3)
    first.run(until=5)  # "killed" after step 5; checkpoints at 3 and 5 (end of run)
    resumed = trainer(tmp_path, checkpoint_every=3)
    assert resumed.resume() and resumed.step == 5
    result = resumed.run()
    assert result.step == 8 and result.losses == full_result.losses
    assert all(torch.equal(x, y) for x, y in zip(params(resumed), params(full), strict=True))
    kept = sorted(p.name for p in tmp_path.iterdir())
    assert kept == ["step_00000006", "step_00000008"]  # keep_checkpoints=2


def test_resume_refuses_a_different_run(tmp_path):
    trainer(tmp_path).run(until=2)
    assert not trainer(tmp_path / "empty").resume()
    with pytest.raises(CheckpointError, match="seed"):
        trainer(tmp_path, seed=3).resume()
    assert trainer(tmp_path, steps=20).resume()  # a longer run may continue


def test_bad_training_setups_are_clear_errors():
    with pytest.raises(PolicyConfigError, match="schedule"):
        TrainConfig(schedule="step")
    with pytest.raises(PolicyConfigError, match="batch_size"):
        TrainConfig(batch_size=0)
    with pytest.raises(PolicyError, match="checkpoint_root"):
        trainer(checkpoint_every=2)
    with pytest.raises(PolicyError, match="common"):
        ArrayDataset({"a": ARRAYS["points"], "b": ARRAYS["goal"][:3]})
    model = ContactPolicy(tiny_contact_config())
    with pytest.raises(PolicyError, match="hand"):
        Trainer(model, {"points": ARRAYS["points"], "goal": ARRAYS["goal"]}, TrainConfig())


def test_dropout_runs_are_reproducible_and_resumable(tmp_path):
    config = tiny_dexmove_config(dropout=0.2)
    arrays = dexmove_arrays(32, config, seed=0)

    def make(root=None):
        model = DexMovePolicy(config)
        model.fit_normalization(arrays)
        cfg = TrainConfig(steps=6, batch_size=8, seed=0)
        return Trainer(model, arrays, cfg, checkpoint_root=root)

    full = make()
    torch.manual_seed(1)  # the caller's global RNG must not matter
    losses = full.run().losses
    make(tmp_path).run(until=3)
    torch.manual_seed(2)
    resumed = make(tmp_path)
    assert resumed.resume()
    assert resumed.run().losses == losses
    assert all(torch.equal(x, y) for x, y in zip(params(resumed), params(full), strict=True))
    no_dropout = DexMovePolicy(tiny_dexmove_config())
    no_dropout.fit_normalization(arrays)
    other = Trainer(no_dropout, arrays, TrainConfig(steps=6, batch_size=8, seed=0)).run()
    assert other.losses != losses  # dropout is really active
