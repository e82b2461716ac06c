"""Fixtures: a real decompose artifact of the four Task-A objects and a held_states library of
each Task-A skill (a few IK seed grasps run through held_states' pipeline)."""

from pathlib import Path

import pytest

import stages.decompose.stage  # noqa: F401  (registers the stage)
from pipeline.runner import RunSpec, run_stage
from stages.contacts.config import SceneConfig
from stages.decompose.reader import object_dirs
from stages.held.scene import scene_parts
from stages.held.states import save_library
from stages.held_states.config import HeldStatesConfig
from stages.held_states.library import LIBRARY_DIR
from stages.held_states.seed_grasps import seed_configs
from stages.held_states.stage import _library, plan_items, run_attempts
from tests.settings import fast

REPO = Path(__file__).resolve().parents[3]
TASK_A = ("GraspBall", "PickStick", "PickCan", "PourMug")


@pytest.fixture(scope="session")
def decomposed(tmp_path_factory):
    data = tmp_path_factory.mktemp("primitives_decompose")
    objects = ["ball", "mug", "can_small", "stick"]
    (rep,) = run_stage(RunSpec("decompose", fast({"decompose": {"objects": objects}}), data, REPO))
    return rep.path, object_dirs([rep.path])


@pytest.fixture(scope="session")
def scene_cfg():
    return SceneConfig()


@pytest.fixture(scope="session")
def held(decomposed, scene_cfg, tmp_path_factory):
    """A held_states shard directory with a library per Task-A skill (4 attempts each)."""
    shard = tmp_path_factory.mktemp("primitives_held") / "shard-00000"
    cfg = HeldStatesConfig(skills=TASK_A, max_attempts=4, chunk_size=4)
    grasps = seed_configs(cfg, decomposed[1], scene_cfg)
    refs = {}
    for item in plan_items(cfg, decomposed[1], grasps, scene_cfg):
        rows, stored = run_attempts(cfg, item)
        assert stored, f"no held state of {item.skill} in 4 seed attempts"
        lib = _library(item.skill, stored, rows)
        lib = lib._replace(parts=scene_parts(item.scene_cfg, item.object_xml))
        save_library(shard / LIBRARY_DIR / f"{item.skill}.npz", lib)
        refs[item.skill] = lib.reference
    return shard, refs
