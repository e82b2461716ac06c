"""Fixtures: a real decompose artifact of one cheap procedural object in a tmp data dir."""

from pathlib import Path

import pytest

import stages.contacts.stage  # noqa: F401  (registers the stage)
import stages.decompose.stage  # noqa: F401
from pipeline.runner import RunSpec, run_stage
from tests.settings import fast

REPO = Path(__file__).resolve().parents[3]


def run(stage, data, sections, **kw):
    return run_stage(
        RunSpec(stage=stage, sections=fast(sections), data_root=data, repo_root=REPO, **kw)
    )


@pytest.fixture(scope="session")
def decomposed(tmp_path_factory):
    data = tmp_path_factory.mktemp("contacts_data")
    run("decompose", data, {"decompose": {"objects": ["can_small"]}})
    return data


@pytest.fixture(scope="session")
def can_xml(decomposed):
    return next((decomposed / "decompose").glob("shard-*/objects/can_small/object.xml"))


@pytest.fixture(scope="session")
def ball_xml(tmp_path_factory):
    data = tmp_path_factory.mktemp("ball_data")
    run("decompose", data, {"decompose": {"objects": ["ball"]}})
    return next((data / "decompose").glob("shard-*/objects/ball/object.xml"))


@pytest.fixture(scope="session")
def mug_xml(tmp_path_factory):
    """A many-hull object (the mug: 23 convex hulls), where the hull pruning acts."""
    data = tmp_path_factory.mktemp("mug_data")
    run("decompose", data, {"decompose": {"objects": ["mug"]}})
    return next((data / "decompose").glob("shard-*/objects/mug/object.xml"))
