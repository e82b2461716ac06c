"""The three-way object split: one source, scaled copies follow their base, no overlap."""

import json
from types import SimpleNamespace

import pytest

from pipeline.config import load_params
from stages.decompose.config import DecomposeConfig
from stages.decompose.reader import TEST_OBJECTS, SplitSection
from stages.decompose.sources import list_sources
from stages.train.reader import SplitError, held_out, object_split, with_variants
from tests.stages.train.upstream import REPO


def _artifact(tmp_path, ids):
    """A decompose shard index: ``id -> base`` (a scaled copy ``<base>_x125``)."""
    shard = tmp_path / "shard-00000"
    shard.mkdir()
    index = {o: {"base_id": o.split("_x")[0]} for o in ids}
    (shard / "objects.json").write_text(json.dumps(index))
    return [shard]


def test_scaled_copies_follow_their_base_and_the_rest_trains(tmp_path):
    dirs = _artifact(tmp_path, ["bowl", "bowl_x125", "box", "box_x125", "mouse", "mouse_x125"])
    split = SplitSection(validation=("bowl",), test=("mouse",))
    parts = object_split(split, dirs)
    assert parts.train == ("box", "box_x125")
    assert parts.validation == ("bowl", "bowl_x125")
    assert parts.test == ("mouse", "mouse_x125")
    assert parts.part_of("mouse_x125") == "test"
    grown = with_variants(split, dirs)
    assert grown.validation == ("bowl", "bowl_x125") and grown.test == ("mouse", "mouse_x125")
    view = SimpleNamespace(config=DecomposeConfig(split=split), shard_dirs=dirs)
    assert set(held_out({"decompose": view})) == {"bowl", "bowl_x125", "mouse", "mouse_x125"}


def test_decompose_copies_training_objects_only():
    """The size copies (decompose.scales) of validation and test objects would serve nobody:
    decompose makes none; every training object keeps its copy."""
    cfg = DecomposeConfig()
    ids = [s.object_id for s in list_sources(cfg, REPO)]
    base = [i for i in ids if "_x" not in i]
    held = set(cfg.split.held_out)
    assert held <= set(base)
    assert {f"{o}_x125" for o in base if o not in held} == {i for i in ids if "_x" in i}
    everything = DecomposeConfig(split=SplitSection(validation=(), test=()))
    assert len(list_sources(everything, REPO)) == 2 * len(base)


def test_overlap_is_a_one_line_error(tmp_path):
    with pytest.raises(ValueError, match=r"\['can_large'\] in both validation and test") as e:
        SplitSection(validation=("can_large", "bowl"), test=("can_large",))
    assert "\n" not in str(e.value)
    with pytest.raises(ValueError, match="lists an object twice"):
        SplitSection(validation=(), test=("mouse", "mouse"))
    # a scaled copy listed in the other part than its base
    dirs = _artifact(tmp_path, ["can_large", "can_large_x125"])
    bad = SplitSection(validation=("can_large_x125",), test=("can_large",))
    with pytest.raises(SplitError, match="can_large_x125 is in validation but its base") as e:
        object_split(bad, dirs)
    assert "\n" not in str(e.value)


def test_default_split_is_the_papers_six_categories_none_trained_or_validated():
    params = load_params(REPO / "params.yaml")
    split = params["decompose"]["split"]
    assert "split" not in params["train"]  # one source
    assert tuple(split["test"]) == TEST_OBJECTS
    assert not set(split["validation"]) & set(split["test"])
    catalog = (REPO / "assets" / "objects" / "catalog.yaml").read_text()
    for o in (*split["test"], *split["validation"]):
        assert f"- id: {o}\n" in catalog  # every split object is a catalog object
    study = load_params(REPO / "params.yaml", profile="study")
    assert study["evaluate"]["split"] == "test"
    assert load_params(REPO / "params.yaml")["evaluate"]["split"] == "validation"
