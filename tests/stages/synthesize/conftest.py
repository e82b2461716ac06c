"""Fixtures: real decompose + contacts artifacts (two cheap objects) in a session tmp dir."""

import shutil
from pathlib import Path

import pytest

import stages.synthesize.stage  # noqa: F401  (registers decompose, contacts, synthesize)
from pipeline.runner import RunSpec, run_stage
from tests.settings import fast

REPO = Path(__file__).resolve().parents[3]
SECTIONS = fast(
    {
        "decompose": {"objects": ["can_small", "can_large"]},
        "contacts": {"push_samples": 32, "grasp_samples": 0, "modes": ["push"]},
        "synthesize": {
            "num_shards": 1,
            "configs_per_object": 8,
            "chunk_size": 2,
            "mcap_episodes": 1,
        },
    }
)


def sections(**synth):
    out = {k: dict(v) for k, v in SECTIONS.items()}
    out["synthesize"].update(synth)
    return out


def run(stage, data, secs, **kw):
    return run_stage(
        RunSpec(stage=stage, sections=fast(secs), data_root=data, repo_root=REPO, **kw)
    )


@pytest.fixture(scope="session")
def upstream(tmp_path_factory):
    data = tmp_path_factory.mktemp("synth_data")
    run("decompose", data, SECTIONS)
    run("contacts", data, SECTIONS)
    return data


@pytest.fixture
def data(upstream, tmp_path):
    """A private copy of the upstream artifacts (tests may tamper with it)."""
    dst = tmp_path / "data"
    shutil.copytree(upstream, dst, ignore=shutil.ignore_patterns("synthesize", ".cache"))
    return dst
