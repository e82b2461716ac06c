"""Fixtures of the composite-environment tests (imported by the test modules; not a test
module): a real decompose artifact of the ball, a GraspBall held-state library made by
held_states' pipeline (IK seed grasps), a mask.json of the pair GraspBall + PushButton."""

import json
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
from stages.release.masks import expand_mask, parse_mask
from stages.sim.hand_spec import load_hand_spec
from tests.settings import fast

REPO = Path(__file__).resolve().parents[3]


def write_mask(gathered: Path, task_a: str, task_b: str, mask: str, hand="dexforge_right"):
    """A mask.json as the release stage writes it (the fields the reader checks)."""
    spec = load_hand_spec(hand)
    am = expand_mask(spec, parse_mask(mask))
    doc = {
        "task_a": task_a,
        "task_b": task_b,
        "selector": "heuristic",
        "mask": mask,
        "action_layout": list(spec.action_layout()),
        "task_a_action_mask": am.task_a.astype(int).tolist(),
        "task_b_action_mask": am.task_b.astype(int).tolist(),
    }
    path = gathered / "masks" / f"{task_a}__{task_b}" / "mask.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc))
    return path


@pytest.fixture(scope="session")
def compose_inputs(tmp_path_factory):
    """(scene_cfg, object dirs, held_states shard, gathered release dir)."""
    data = tmp_path_factory.mktemp("compose_data")
    (rep,) = run_stage(RunSpec("decompose", fast({"decompose": {"objects": ["ball"]}}), data, REPO))
    objects = object_dirs([rep.path])
    scene_cfg = SceneConfig()
    shard = data / "held_states" / "shard-00000"
    cfg = HeldStatesConfig(skills=("GraspBall",), max_attempts=4, chunk_size=4)
    grasps = seed_configs(cfg, objects, scene_cfg)
    for item in plan_items(cfg, objects, grasps, scene_cfg):
        rows, stored = run_attempts(cfg, item)
        assert stored, f"no held state of {item.skill} in 4 seed attempts"
        lib = _library(item.skill, stored, rows)
        lib = lib._replace(parts=scene_parts(item.scene_cfg, item.object_xml))
        save_library(shard / LIBRARY_DIR / f"{item.skill}.npz", lib)
    gathered = data / "release" / "gathered"
    write_mask(gathered, "GraspBall", "PushButton", "00101")
    return scene_cfg, objects, shard, gathered


@pytest.fixture(scope="session")
def world(compose_inputs):
    """The pair GraspBall + PushButton without base policies."""
    from stages.compose.vec_env import load_pair

    scene_cfg, objects, shard, gathered = compose_inputs
    return load_pair(
        "GraspBall",
        "PushButton",
        scene_cfg=scene_cfg,
        object_dirs=objects,
        held_dirs=[shard],
        held_source="ik",
        release_gathered=gathered,
        primitives_dirs=None,
    )
