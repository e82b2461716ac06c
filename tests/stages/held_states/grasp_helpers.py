"""IK seed grasps laid out like contacts rows (shared by the held_states and release tests)."""

import numpy as np

from stages.held.scene import skill_scene
from stages.held_states.library import GraspConfigs
from stages.held_states.seed_grasps import seed_grasps

SHAPES = {"ball": ("sphere", (0.0365,)), "mug": ("cylinder", (0.04, 0.041))}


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
