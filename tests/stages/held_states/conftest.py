"""Fixtures: a real decompose artifact of two objects and IK seed grasps on them."""

from pathlib import Path

import numpy as np
import pytest

import stages.decompose.stage  # noqa: F401  (registers the stage)
from pipeline.runner import RunSpec, run_stage
from stages.contacts.config import SceneConfig
from stages.decompose.stage import object_dirs
from stages.held_states.config import HeldStatesConfig
from stages.held_states.library import GraspConfigs, skill_scene
from stages.held_states.seed_grasps import seed_grasps
from stages.held_states.stage import plan_items, run_attempts

REPO = Path(__file__).resolve().parents[3]
SHAPES = {"ball": ("sphere", (0.0365,)), "mug": ("cylinder", (0.04, 0.041))}


@pytest.fixture(scope="session")
def decomposed(tmp_path_factory):
    data = tmp_path_factory.mktemp("decompose_data")
    (rep,) = run_stage(RunSpec("decompose", {"decompose": {"objects": ["ball", "mug"]}}, data, REPO))
    return rep.path, object_dirs([rep.path])


@pytest.fixture(scope="session")
def scene_cfg():
    return SceneConfig()


def make_grasps(scene_cfg, objects, count=8, seed=0) -> dict[str, GraspConfigs]:
    """IK seed grasps per object, as the contacts artifact would give them."""
    out = {}
    for k, (object_id, (shape, size)) in enumerate(SHAPES.items()):
        scene = skill_scene(scene_cfg, str(objects[object_id] / "object.xml"))
        g = seed_grasps(scene, shape, size, count, np.random.default_rng(seed + k), standoff=0.006)
        out[object_id] = GraspConfigs(
            np.arange(count) + 1000 * k, g.hand_q, g.object_pose, g.in_contact
        )
    return out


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
