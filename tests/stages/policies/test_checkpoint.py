"""Tests of checkpoints: bit-identical round trips, JSON config, clear failures."""

import json

import numpy as np
import pytest
import torch

from stages.policies import (
    CheckpointError,
    ContactPolicy,
    DexMovePolicy,
    TaFoNet,
    load_model,
    save_checkpoint,
)
from stages.policies.base import UnknownModelKindError
from stages.policies.checkpoint import CONFIG_FILE, MODEL_FILE, latest_checkpoint, step_dir
from tests.stages.policies.synthetic import (
    contact_arrays,
    dexmove_arrays,
    marker_layout,
    tafonet_arrays,
    tiny_contact_config,
    tiny_dexmove_config,
    tiny_tafonet_config,
)


def tensors(arrays):
    return {k: torch.from_numpy(np.asarray(v, dtype=np.float32)) for k, v in arrays.items()}


def build(kind):
    """A fitted model, perturbed away from its init, and a function computing its outputs."""
    if kind == "tafonet":
        c = tiny_tafonet_config(init_seed=1)
        arrays = tafonet_arrays(4, c.history, c.future)
        model = TaFoNet(c, marker_layout(radius=0.01))
        b = tensors(arrays)

        def run(m):
            return m.predict(b["tactile"][:, : c.history], b["object_pose"], b["goal"]).forces

    elif kind == "dexmove":
        c = tiny_dexmove_config(init_seed=1, sampler="heun")
        arrays = dexmove_arrays(4, c)
        model = DexMovePolicy(c)
        b = tensors(arrays)

        def run(m):
            return m.sample(b, generator=torch.Generator().manual_seed(0)).wrist

    else:
        c = tiny_contact_config(init_seed=1)
        arrays = contact_arrays(4, c)
        model = ContactPolicy(c)
        b = tensors(arrays)

        def run(m):
            return m.sample(b, generator=torch.Generator().manual_seed(0))

    model.fit_normalization(arrays)
    with torch.no_grad():
        gen = torch.Generator().manual_seed(7)
        for p in model.parameters():
            p.add_(0.05 * torch.randn(p.shape, generator=gen))
    return model.eval(), run


@pytest.mark.parametrize("kind", ["tafonet", "dexmove", "contact"])
def test_round_trip_gives_bit_identical_outputs(tmp_path, kind):
    model, run = build(kind)
    path = save_checkpoint(tmp_path / "ckpt", model, extra={"note": "x"})
    meta = json.loads((path / CONFIG_FILE).read_text())
    assert meta["kind"] == kind and meta["extra"] == {"note": "x"}
    assert meta["config"]["init_seed"] == 1
    loaded = load_model(path)
    assert type(loaded) is type(model) and loaded.config == model.config
    assert not loaded.training
    assert torch.equal(run(loaded), run(model))
    state, back = model.state_dict(), loaded.state_dict()
    assert all(torch.equal(state[k], back[k]) for k in state)
    assert [p.name for p in tmp_path.iterdir()] == ["ckpt"]  # no temporary leftovers


def test_overwrite_replaces_the_checkpoint(tmp_path):
    model, run = build("contact")
    save_checkpoint(tmp_path / "c", model)
    with torch.no_grad():
        model.velocity_out.bias.add_(1.0)
    save_checkpoint(tmp_path / "c", model)
    assert torch.equal(run(load_model(tmp_path / "c")), run(model))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c"]


def test_broken_checkpoints_raise_errors_naming_the_file(tmp_path):
    model, _ = build("dexmove")
    path = save_checkpoint(tmp_path / "ckpt", model)
    meta = json.loads((path / CONFIG_FILE).read_text())

    (path / CONFIG_FILE).write_text(json.dumps({**meta, "kind": "resnet"}))
    with pytest.raises(UnknownModelKindError, match="dexmove"):
        load_model(path)
    (path / CONFIG_FILE).write_text(json.dumps({**meta, "format": 99}))
    with pytest.raises(CheckpointError, match="format"):
        load_model(path)
    bad = {**meta, "config": {**meta["config"], "d_model": 32}}
    (path / CONFIG_FILE).write_text(json.dumps(bad))
    with pytest.raises(CheckpointError, match=MODEL_FILE):
        load_model(path)
    (path / CONFIG_FILE).write_text(json.dumps({**meta, "config": {**meta["config"], "x": 1}}))
    with pytest.raises(ValueError, match="unknown key 'DexMoveConfig.x'; valid keys"):
        load_model(path)
    (path / CONFIG_FILE).write_text(json.dumps(meta))
    (path / MODEL_FILE).write_bytes(b"garbage")
    with pytest.raises(CheckpointError, match="cannot be read"):
        load_model(path)
    with pytest.raises(CheckpointError, match="does not exist"):
        load_model(tmp_path / "missing")


def test_latest_checkpoint_ignores_incomplete_directories(tmp_path):
    assert latest_checkpoint(tmp_path) is None
    model, _ = build("contact")
    for step in (5, 10):
        save_checkpoint(step_dir(tmp_path, step), model, train_state={"step": step})
    step_dir(tmp_path, 20).mkdir()  # a crashed write: no files
    assert latest_checkpoint(tmp_path) == step_dir(tmp_path, 10)


@pytest.mark.parametrize("kind", ["contact", "dexmove"])
def test_a_checkpoint_from_older_code_is_refused_not_misread(tmp_path, kind):
    """A config.json lacking a setting this code's config has (e.g. a contact model saved
    before ``frame`` existed, meant in the table frame) would load with today's default
    (the goal frame): a silent misload. It is a one-line error naming the settings."""
    model, _ = build(kind)
    path = save_checkpoint(tmp_path / "ckpt", model)
    meta = json.loads((path / CONFIG_FILE).read_text())
    assert load_model(path) is not None  # everything saved: loads
    key = "frame" if kind == "contact" else "d_model"
    old = {**meta, "config": {k: v for k, v in meta["config"].items() if k != key}}
    (path / CONFIG_FILE).write_text(json.dumps(old))
    with pytest.raises(CheckpointError, match=rf"predates the settings \['{key}'\]") as err:
        load_model(path)
    assert "\n" not in str(err.value) and "train --force" in str(err.value)
