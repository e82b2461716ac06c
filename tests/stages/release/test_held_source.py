"""release.held_source: which held-state library release loads and starts its trials from."""

import shutil
from pathlib import Path

import pytest

from pipeline.config import build_config
from pipeline.errors import ConfigError
from pipeline.registry import UpstreamView
from stages.held.states import LibraryError
from stages.release.config import ReleaseConfig
from stages.release.stage import Release

REPO = Path(__file__).resolve().parents[3]


def test_a_run_loads_only_the_library_it_starts_from():
    ik = ("decompose", "contacts", "held_states")
    assert Release.reads(ReleaseConfig(held_source="ik")) == ik
    assert Release.reads(ReleaseConfig(held_source="policy")) == (
        "decompose",
        "contacts",
        "held_policy",
    )
    # the graph keeps both (params hash, code version, dvc.yaml deps)
    assert {"held_states", "held_policy"} <= set(Release.inputs)


def test_an_unknown_source_is_a_one_line_error():
    with pytest.raises(ConfigError) as err:
        build_config(ReleaseConfig, {"held_source": "scripted"}, "release")
    msg = str(err.value)
    assert "\n" not in msg and "held_source" in msg and "policy" in msg and "ik" in msg


def test_the_policy_source_plans_from_the_held_policy_artifact(held_upstream, tmp_path):
    upstream, root = held_upstream
    ik = ReleaseConfig(skills=("GraspBall",), trials_per_mask=1, held_source="ik")
    policy = ReleaseConfig(skills=("GraspBall",), trials_per_mask=1, held_source="policy")
    # a held_policy artifact has held_states' layout: the same library file plans the same
    # trials, from the held_policy artifact's directory
    lib_dir = tmp_path / "held_policy" / "shard-00000"
    shutil.copytree(upstream["held_states"].shard_dirs[0] / "held_states", lib_dir / "held_states")
    views = {**upstream, "held_policy": UpstreamView("held_policy", (lib_dir,), ({},), None)}
    no_ik = {k: v for k, v in views.items() if k != "held_states"}
    a = Release().plan(ik, upstream, REPO)
    b = Release().plan(policy, no_ik, REPO)
    assert [(i.skill, i.start, i.stop) for i in a] == [(i.skill, i.start, i.stop) for i in b]
    assert {i.held_dirs for i in b} == {(str(lib_dir),)}
    assert {i.held_source for i in b} == {"policy"}
    # an empty held_policy artifact: one line naming held_policy, not held_states
    empty = {**no_ik, "held_policy": UpstreamView("held_policy", (tmp_path,), ({},), None)}
    with pytest.raises(LibraryError) as err:
        Release().plan(policy, empty, REPO)
    msg = str(err.value)
    assert "\n" not in msg and "held_policy artifact has no held state for skill 'GraspBall'" in msg
