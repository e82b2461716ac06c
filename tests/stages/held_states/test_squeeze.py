"""The squeeze past a grasp: every squeezing finger presses, joints at their limit or not."""

import mujoco
import numpy as np

from stages.held.scene import skill_scene
from stages.held_states.simulate import squeeze_targets


def _setup(decomposed, scene_cfg):
    scene = skill_scene(scene_cfg, str(decomposed[1]["ball"] / "object.xml"))
    data = mujoco.MjData(scene.model)
    hand = scene.hand
    wrist = np.array([0.05, 0.0, 0.1, 0.0, 0.0, 0.0])
    open_a = scene.pose_ctrl(data, hand.pose_vector("open"), wrist)
    neutral = scene.pose_ctrl(data, hand.pose_vector("neutral"), wrist)
    curl = neutral.copy()
    curl[6:] -= open_a[6:]
    ids = scene.actuator_ids
    hi = scene.model.actuator_ctrlrange[ids, 1]
    return scene, hand, open_a, neutral, curl, hi


def test_the_squeeze_goes_on_along_the_closing_direction(decomposed, scene_cfg):
    scene, hand, open_a, neutral, curl, _ = _setup(decomposed, scene_cfg)
    preshape = open_a.copy()
    out = squeeze_targets(scene, neutral, preshape, 0.2, curl)
    np.testing.assert_array_equal(out[:6], neutral[:6])
    for finger in hand.fingers:
        idx = hand.finger_action_indices(finger.name)
        step = neutral[idx] - preshape[idx]
        moved = out[idx] - neutral[idx]
        np.testing.assert_allclose(moved, 0.2 * step / np.linalg.norm(step), atol=1e-12)


def test_a_finger_at_its_knuckle_limit_still_presses_with_its_other_joints(decomposed, scene_cfg):
    # a pinching finger whose closing direction is its fully flexed knuckle alone: without the
    # curl it would not squeeze at all (its target clipped back to the grasp)
    scene, hand, open_a, neutral, curl, hi = _setup(decomposed, scene_cfg)
    idx = hand.finger_action_indices("mf")
    grasp = open_a.copy()
    knuckle = idx[int(np.argmax(curl[idx]))]  # the joint the curl moves most
    grasp[knuckle] = hi[knuckle]
    preshape = open_a.copy()
    plain = squeeze_targets(scene, grasp, preshape, 0.3)
    np.testing.assert_allclose(plain[idx], grasp[idx])  # clipped: no squeeze at all
    out = squeeze_targets(scene, grasp, preshape, 0.3, curl)
    moved = out[idx] - grasp[idx]
    assert moved[idx == knuckle].item() == 0.0
    assert np.linalg.norm(moved) > 0.2 and np.all(moved >= -1e-12)
    assert np.all(out[idx] <= hi[idx] + 1e-12)
