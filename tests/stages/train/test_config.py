"""train's sections and the network configs share one declaration per setting
(stages/policies/settings.py), and build_model hands every shared setting to the network."""

import dataclasses

import pytest

from pipeline.config import ConfigError, build_config
from stages.policies.settings import ContactSettings, DexMoveSettings, TaFoNetSettings
from stages.train.config import TrainStageConfig
from stages.train.stage import build_model

SHARED = {"tafonet": TaFoNetSettings, "dexmove": DexMoveSettings, "contact": ContactSettings}
# small values that differ from every default, so a setting build_model drops shows
TINY = {
    "tafonet": {"d_model": 12, "n_heads": 3, "spatial_dim": 6, "spatial_heads": 3,
                "spatial_layers": 2, "fusion_layers": 2},
    "dexmove": {"d_model": 12, "n_heads": 3, "encoder_layers": 1, "decoder_layers": 3,
                "sampler_steps": 3, "object_frame": False, "wrist_rotation": "euler",
                "hand_history": False, "history_noise": 0.2},
    "contact": {"n_points": 24, "point_width": 12, "d_model": 20, "n_blocks": 3,
                "sampler_steps": 3, "anchor": "none", "frame": "goal", "score_weight": 0.5},
}  # fmt: skip


def test_sections_and_network_configs_derive_from_the_same_settings():
    for name, settings in SHARED.items():
        section = type(getattr(TrainStageConfig(), name))
        assert issubclass(section, settings)
        assert set(TINY[name]) == {f.name for f in dataclasses.fields(settings)}


@pytest.mark.parametrize(
    "model",
    ["tafonet", "tafonet_no_shear", "dexmove", "dexmove_no_force", "dexmove_no_tactile", "contact"],
)
def test_build_model_hands_every_shared_setting_to_the_network(model):
    section = "tafonet" if model.startswith("tafonet") else model.split("_no_")[0]
    cfg = build_config(TrainStageConfig, {section: TINY[section]}, "train")
    net = build_model(model, cfg, "dexforge_right")
    for key, value in TINY[section].items():
        assert getattr(net.config, key) == value, key
    assert net.config.init_seed == cfg.seed


def test_a_shared_setting_is_checked_the_same_way_in_both_places():
    with pytest.raises(ConfigError, match="train.dexmove.d_model=10 is invalid; expected a mult"):
        build_config(TrainStageConfig, {"dexmove": {"d_model": 10, "n_heads": 4}}, "train")
    with pytest.raises(ConfigError, match="train.contact.anchor: 'side' is not valid"):
        build_config(TrainStageConfig, {"contact": {"anchor": "side"}}, "train")


def test_a_model_asks_a_cluster_for_as_many_cpus_as_its_torch_threads():
    from pipeline.ray_executor import task_options
    from stages.primitives.config import PrimitivesConfig
    from stages.primitives.stage import Primitives
    from stages.train.stage import Train

    for stage, config, section in (
        (Train, TrainStageConfig, "train"),
        (Primitives, PrimitivesConfig, "primitives"),
    ):
        cfg = build_config(config, {"threads": 3}, section)
        assert stage().resources(cfg) == {"CPU": 3.0}
        assert task_options(stage().resources(cfg))["num_cpus"] == 3.0
        assert stage().resources(config()) == {"CPU": 1.0}  # the default: one thread
