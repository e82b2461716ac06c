"""The caging pinch of the scripted reference (stages/relocation/carry.py)."""

import math

import numpy as np
import pytest

from pipeline.config import build_config
from stages.contacts.config import ContactsConfig
from stages.decompose.reader import object_dirs
from stages.relocation.carry import (
    CarryPlanner,
    grasp_placement,
    is_revolution,
    pinch_axis,
    squeeze_for,
    wrist_turn_feasible,
)
from stages.relocation.contact import ContactConfig, planar_yaw
from stages.relocation.harness import Rollout, Simulation, Task, TaskSpec
from stages.relocation.scripted import scripted_controller
from stages.sim.scene_config import scene_from_config
from stages.synthesize.config import SynthesizeConfig
from stages.train.reader import grasp_configs
from tests.stages.relocation.pinch import SECS, pinch_artifacts
from tests.stages.train.upstream import run


@pytest.fixture(scope="module")
def pinch(tmp_path_factory):
    """The can's scene and grasp-mode configurations (:mod:`tests.stages.relocation.pinch`)."""
    data = pinch_artifacts(tmp_path_factory)
    objects = object_dirs(sorted((data / "decompose").glob("shard-*")))
    contacts = build_config(ContactsConfig, SECS["contacts"], "contacts")
    scene = scene_from_config(contacts, objects["can_large"] / "object.xml")
    configs = grasp_configs(sorted((data / "contacts").glob("shard-*")))
    assert configs and all(c.in_contact[-1] and c.in_contact[:-1].any() for c in configs)
    return scene, configs


def test_wrist_turn_check_sees_the_yaw_hinge_limit():
    hand = np.zeros(28)
    hand[5] = 2.9  # the yaw hinge near its +pi limit
    assert wrist_turn_feasible(hand, -1.2)
    assert not wrist_turn_feasible(hand, 0.5)
    assert wrist_turn_feasible(np.zeros(28), math.radians(90))


def test_pinch_axis_points_where_the_fingers_push():
    normals = np.zeros((5, 3))
    normals[0] = (-1.0, 0.0, 0.0)  # finger on the -x side: pushes toward +x
    normals[4] = (1.0, 0.0, 0.0)  # thumb on the +x side
    cfg = ContactConfig(0, "o", np.zeros(28), np.array([0, 0, 0, 1.0, 0, 0, 0]),
                        np.array([1, 0, 0, 0, 1], bool), normals)  # fmt: skip
    assert pinch_axis(cfg, 4) == pytest.approx(0.0)
    turned = cfg._replace(object_pose=np.array([0, 0, 0, math.cos(0.5), 0, 0, math.sin(0.5)]))
    assert pinch_axis(turned, 4) == pytest.approx(1.0)


@pytest.mark.slow
def test_revolution_check_and_bad_planner_arguments(pinch, tmp_path):
    scene, configs = pinch
    assert is_revolution(scene)
    run("decompose", tmp_path, {"decompose": {"objects": ["book"]}})
    book = object_dirs(sorted((tmp_path / "decompose").glob("shard-*")))["book"]
    contacts = build_config(ContactsConfig, SECS["contacts"], "contacts")
    assert not is_revolution(scene_from_config(contacts, book / "object.xml"))
    assert 0.05 <= squeeze_for(scene) <= 0.4
    with pytest.raises(ValueError, match="squeeze"):
        CarryPlanner(scene, configs[0].hand_q, 20.0, 2, squeeze=-0.1)


@pytest.mark.slow
def test_pinch_turns_and_carries_the_can_that_a_push_cannot_turn(pinch):
    scene, configs = pinch
    synth = SynthesizeConfig()
    sim = Simulation(scene, synth.fps, synth.contact_tolerance)
    rest = scene.object_rest_pose
    start = np.array([rest[0], rest[1], float(planar_yaw(rest[3:]))])
    goal = start + np.array([0.05, 0.0, math.radians(-60)])
    hand = grasp_placement(scene, configs, start, goal)
    assert hand is not None and wrist_turn_feasible(hand, math.radians(-60))
    most = max(configs, key=lambda c: c.in_contact.sum())  # more pads than a two-point hinge
    assert most.in_contact.sum() >= 3
    np.testing.assert_allclose(hand[6:], most.hand_q[6:], atol=1e-5)
    control = scripted_controller(scene, [], configs, start, goal, synth.fps, 2)
    assert control.mode == "grasp"
    np.testing.assert_allclose(control.hand, hand)
    # the fingers close past the placement before the wrist moves
    first = control.planner([sim.observe()], goal)
    assert np.abs(first.wrist[1] - first.wrist[0]).max() < 1e-9
    assert np.abs(control.planner.closed - hand[6:]).max() > 0.04
    cfg = TaskSpec(max_time=2.0)
    res = Rollout(sim, cfg).run(Task("can_large", "A", 2, goal, start), hand, control.planner)
    assert res.success, res[:5]
    yaw = res.frames["observation.object_pose_planar"][:, 2]
    assert abs(yaw[-1] - start[2]) > math.radians(50)  # turned by fingertip friction
    tilt = np.degrees(
        np.arccos(
            np.clip(1 - 2 * (res.frames["observation.object_pose"][:, 4:6] ** 2).sum(1), -1, 1)
        )
    )
    assert tilt.max() < 10.0  # held upright, still sliding on the table
    z = res.frames["observation.object_pose"][:, 2]
    assert np.abs(z - rest[2]).max() < 0.005  # never lifted


def test_grasp_placement_is_the_smallest_key_over_every_configuration(pinch):
    """The early exit of :func:`grasp_placement` (most fingers first) picks what an exhaustive
    search picks: the first configuration and turn, in config order, with the smallest
    (wrist turn infeasible, -fingers, thumb-push rank) key."""
    from stages.relocation.geometry import rotate_sample

    scene, configs = pinch
    rest = scene.object_rest_pose
    start = np.array([rest[0], rest[1], float(planar_yaw(rest[3:]))])
    empty = np.zeros((1, 3), np.float32)
    # reversed: the configurations with the most fingers no longer come first
    configs = list(reversed(configs))
    checked = 0
    for angle in np.linspace(-math.pi, math.pi, 9)[:-1]:
        for dyaw in (-3.0, -1.4, 0.0, 1.4, 3.0):
            goal = start + np.array([0.07 * math.cos(angle), 0.07 * math.sin(angle), dyaw])
            want = math.atan2(goal[1] - start[1], goal[0] - start[0])
            best = None
            for c in configs:
                d = float(np.angle(np.exp(1j * (want - pinch_axis(c, 4)))))
                for rank, turn in enumerate((d, float(np.angle(np.exp(1j * (d + math.pi)))))):
                    centre = np.asarray(c.object_pose[:2], dtype=np.float64)
                    _, _, h = rotate_sample(
                        empty, np.zeros(3), c.hand_q, turn, centre, scene.hand_pos
                    )
                    h = h.astype(np.float64)
                    key = (not wrist_turn_feasible(h, dyaw), -int(c.in_contact.sum()), rank)
                    if best is None or key < best[0]:
                        best = (key, h)
            np.testing.assert_array_equal(grasp_placement(scene, configs, start, goal), best[1])
            checked += 1
    assert checked == 40
