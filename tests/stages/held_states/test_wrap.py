"""Wrapping the fingers a contacts grasp leaves free (held_states' pre-grasp closure)."""

import mujoco
import numpy as np

from stages.held.scene import skill_scene
from stages.held_states.config import HeldStatesConfig
from stages.held_states.library import GraspConfigs
from stages.held_states.simulate import _self_collides, wrap_targets
from stages.held_states.stage import plan_items


def test_free_fingers_target_neutral_and_placed_fingers_keep_their_targets(decomposed, scene_cfg):
    scene = skill_scene(scene_cfg, str(decomposed[1]["ball"] / "object.xml"))
    data = mujoco.MjData(scene.model)
    hand = scene.hand
    wrist = np.array([0.05, 0.0, 0.1, 0.0, 0.0, 0.0])  # high above the ball
    grasp = scene.pose_ctrl(data, hand.pose_vector("open"), wrist)
    free = np.array([True, False, True, False, False])
    out = wrap_targets(scene, data, grasp, free)
    neutral = scene.pose_ctrl(data, hand.pose_vector("neutral"), wrist)
    for i, finger in enumerate(hand.fingers):
        idx = hand.finger_action_indices(finger.name)
        want = neutral[idx] if free[i] else grasp[idx]
        np.testing.assert_allclose(out[idx], want)
    np.testing.assert_array_equal(out[:6], grasp[:6])
    # a wrap that would drive a finger into its neighbour is left out: ring curled, little free
    curled = hand.pose_vector("open").copy()
    ring = hand.finger_joint_indices("rf")
    curled[ring] = scene.model.jnt_range[
        [scene.model.joint(j).id for j in np.asarray(hand.finger_joints)[ring]], 1
    ]
    grasp2 = scene.pose_ctrl(data, curled, wrist)
    out2 = wrap_targets(scene, data, grasp2, np.array([False, False, False, True, False]))
    assert not _self_collides(scene, data, out2)


def test_plan_items_carry_free_fingers_only_when_wrapping(decomposed, grasps, scene_cfg):
    cfg = HeldStatesConfig(skills=("GraspBall",), max_attempts=3, chunk_size=3)
    g = grasps["ball"]
    contact = np.zeros((len(g.config_id), 5), dtype=bool)
    contact[:, [0, 4]] = True
    configs = {"ball": GraspConfigs(g.config_id, g.hand_q, g.object_pose, contact)}
    (plain,) = plan_items(cfg, decomposed[1], configs, scene_cfg)
    (wrapped,) = plan_items(cfg, decomposed[1], configs, scene_cfg, wrap=True)
    assert plain.free is None
    np.testing.assert_array_equal(wrapped.free, ~contact[:3])
