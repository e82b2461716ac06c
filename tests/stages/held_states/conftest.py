"""Fixtures: a real decompose artifact of two objects and IK seed grasps on them."""

from pathlib import Path

import pytest

import stages.decompose.stage  # noqa: F401  (registers the stage)
from pipeline.runner import RunSpec, run_stage
from stages.contacts.config import SceneConfig
from stages.decompose.reader import object_dirs
from stages.held_states.config import HeldStatesConfig
from stages.held_states.stage import plan_items, run_attempts
from tests.settings import fast
from tests.stages.held_states.grasp_helpers import make_grasps

REPO = Path(__file__).resolve().parents[3]


@pytest.fixture(scope="session")
def decomposed(tmp_path_factory):
    data = tmp_path_factory.mktemp("decompose_data")
    (rep,) = run_stage(
        RunSpec(
            "decompose",
            fast({"decompose": {"objects": ["ball", "mug", "can_small", "stick"]}}),
            data,
            REPO,
        )
    )
    return rep.path, object_dirs([rep.path])


@pytest.fixture(scope="session")
def scene_cfg():
    return SceneConfig()


@pytest.fixture(scope="session")
def grasps(decomposed, scene_cfg):
    return make_grasps(scene_cfg, decomposed[1])


@pytest.fixture(scope="session")
def ball_run(decomposed, scene_cfg, grasps):
    """Held-state attempts of GraspBall on 8 seed grasps: (cfg, items, attempts, stored)."""
    cfg = HeldStatesConfig(skills=("GraspBall",), max_attempts=8, chunk_size=4)
    items = plan_items(cfg, decomposed[1], grasps, scene_cfg)
    attempts, stored = [], []
    for item in items:
        a, s = run_attempts(cfg, item)
        attempts += a
        stored += s
    return cfg, items, attempts, stored
