"""Placement post-processing (pad projection, retreat), the scripted reference, diagnostics."""

import numpy as np
import pytest
import torch

from pipeline.config import build_config
from stages.contacts.config import ContactsConfig
from stages.contacts.reader import read_contacts, to_numpy
from stages.decompose.reader import object_dirs
from stages.evaluate.config import EvaluateConfig
from stages.evaluate.diagnose import Placement, failure_breakdown, failure_mode
from stages.evaluate.policies import PlacementSearch, place_hand, placement_rank
from stages.relocation.carry import wrist_turn_feasible
from stages.relocation.contact import planar_yaw
from stages.relocation.harness import Rollout, RolloutResult, Simulation, Task
from stages.relocation.placement import PadProjector
from stages.relocation.scripted import ScriptedPlanner, scripted_placement
from stages.sim.scene_config import scene_from_config
from stages.synthesize.config import SynthesizeConfig
from stages.synthesize.reader import push_configs
from tests.stages.train.upstream import SECTIONS

pytestmark = pytest.mark.slow


def _scene(trained, obj=None):
    contacts = build_config(ContactsConfig, SECTIONS["contacts"], "contacts")
    synth = build_config(SynthesizeConfig, SECTIONS["synthesize"], "synthesize")
    table = read_contacts(sorted((trained / "contacts").glob("shard-*")))
    objects = object_dirs(sorted((trained / "decompose").glob("shard-*")))
    ids = table.column("object_id").to_pylist()
    obj = obj or ids[0]
    row = ids.index(obj)
    xml = objects[obj] / "object.xml"
    scene = scene_from_config(contacts, xml)
    sim = Simulation(scene, synth.fps, synth.contact_tolerance)
    return sim, xml, to_numpy(table, "hand_q")[row].astype(np.float64)


def _shift_toward(sim, hand, distance):
    d = sim._pose_hand(hand)
    tip = d.xpos[sim.scene.tip_body_ids[int(np.argmin(sim.tip_distances(d)))], :2]
    toward = sim.scene.object_rest_pose[:2] - tip
    out = hand.copy()
    out[:2] += distance * toward / np.linalg.norm(toward)
    return out


def test_projection_puts_a_hovering_pad_back_on_the_surface(trained):
    sim, xml, hand = _scene(trained)
    away = _shift_toward(sim, hand, -0.015)
    assert sim.placement_gap(away) > 0.01
    proj = PadProjector(sim.scene, xml).project(away[None])
    assert proj.touching[0].any() and proj.tip_error[0] < 2e-3
    assert sim.placement_gap(proj.hands[0]) < 0.003
    with pytest.raises(ValueError, match="reach"):
        PadProjector(sim.scene, xml, reach=0.0)


def test_retreat_backs_a_penetrating_hand_off_to_the_limit(trained):
    sim, _, hand = _scene(trained)
    deep = _shift_toward(sim, hand, 0.02)
    assert sim.check_placement(deep)[1] > 0.005
    out = sim.retreat(deep, 0.005)
    assert sim.check_placement(out)[1] <= 0.005
    assert np.linalg.norm(out[:3] - deep[:3]) <= 0.03 + 1e-9
    np.testing.assert_array_equal(sim.retreat(hand, 0.05), hand)  # within the limit: unchanged


def test_scripted_controller_pushes_the_object_to_a_near_goal(trained):
    contacts = type("View", (), {})()
    contacts.shard_dirs = tuple(sorted((trained / "contacts").glob("shard-*")))
    every = push_configs({"contacts": contacts}, SynthesizeConfig(configs_per_object=0))
    obj = next(c.object_id for c in every if c.object_id.startswith("can"))
    configs = [c for c in every if c.object_id == obj]
    sim, _, _ = _scene(trained, obj)
    rest = sim.scene.object_rest_pose
    start = np.array([rest[0], rest[1], float(planar_yaw(rest[3:]))])
    goal = start + np.array([0.05, 0.0, 0.0])
    hand = scripted_placement(sim.scene, configs, start, goal)
    assert sim.push_alignment(hand, goal[:2] - start[:2]) > 0.9  # pads behind the object
    cfg = EvaluateConfig(max_time=1.5).task_spec()
    res = Rollout(sim, cfg).run(
        Task(obj, "A", 0, goal, start), hand, ScriptedPlanner(sim.scene, hand, sim.fps, 2)
    )
    start_err = 0.05
    assert res.position_error < start_err - 0.02, res  # moved most of the way toward the goal


def _result(success, reason, pos, yaw):
    return RolloutResult(success, reason, 1.0, pos, yaw, [], {})


def test_failure_modes_follow_the_documented_order():
    cfg = EvaluateConfig()
    good = Placement(2, 0.0, 0.0, 1.0)
    moved = {"object_travel": 0.05, "progress": 0.03}
    assert failure_mode(_result(True, "success", 0.01, 1), good, moved, cfg) == "success"
    assert failure_mode(_result(False, "tipped", 0.1, 1), good, moved, cfg) == "tipped"
    deep = Placement(2, 0.02, -0.02, 1.0)
    assert failure_mode(_result(False, "timeout", 0.1, 1), deep, moved, cfg) == (
        "placement_penetrates"
    )
    far = Placement(0, 0.0, 0.05, 1.0)
    assert failure_mode(_result(False, "timeout", 0.1, 1), far, moved, cfg) == "placement_miss"
    side = Placement(1, 0.0, 0.0, -0.3)
    assert failure_mode(_result(False, "timeout", 0.1, 1), side, moved, cfg) == (
        "placement_wrong_side"
    )
    still = {"object_travel": 0.001, "progress": 0.0}
    assert failure_mode(_result(False, "timeout", 0.06, 1), good, still, cfg) == "no_motion"
    back = {"object_travel": 0.05, "progress": -0.01}
    assert failure_mode(_result(False, "timeout", 0.08, 1), good, back, cfg) == "wrong_way"
    assert failure_mode(_result(False, "timeout", 0.01, 30), good, moved, cfg) == "yaw_short"
    assert failure_mode(_result(False, "timeout", 0.04, 3), good, moved, cfg) == "position_short"
    recs = [
        {
            "method": "m",
            "failure": "success",
            "success": True,
            "placement_touching": 1,
            "progress": 0.05,
            "max_tilt": 4.0,
        },
        {
            "method": "m",
            "failure": "no_motion",
            "success": False,
            "placement_touching": 0,
            "progress": 0.0,
            "max_tilt": 30.0,
        },
    ]
    out = failure_breakdown(recs)["m"]
    assert out["modes"]["success"] == 1 and out["modes"]["no_motion"] == 1
    assert out["placement_touching_rate"] == 0.5 and out["mean_progress_m"] == 0.025
    assert out["mean_max_tilt_deg"] == 17.0 and out["mean_max_tilt_deg_success"] == 4.0


def test_placement_rank_prefers_shallow_pinches_then_touching_fingertips():
    from stages.evaluate.policies import placement_rank

    def rank(pen, touching, pinch=True, step=0.001, cos=0.9, gap=0.0):
        return placement_rank(pen, 0.005, step, pinch, cos, touching, gap)

    # a pinch 1 mm deep beats one 5 mm deep that touches with more fingertips ...
    assert rank(0.001, 3) > rank(0.0049, 4)
    # ... within the same millimetre more touching fingertips win, then less penetration
    assert rank(0.0012, 4) > rank(0.0008, 3)
    assert rank(0.0008, 3) > rank(0.0012, 3)
    # over the limit loses to anything within it; a pinch beats no pinch whatever its depth
    assert rank(0.0049, 1) > rank(0.006, 5)
    assert rank(0.0049, 3) > rank(0.0, 5, pinch=False)
    # step 0: touching fingertips before depth (the ranking without the depth criterion)
    assert rank(0.0049, 4, step=0.0) > rank(0.001, 3, step=0.0)
    # a pinch clear of the rim beats one at the rim whatever else; any pinch beats none
    at_rim = placement_rank(0.0, 0.005, 0.0, True, 1.0, 5, 0.0, False)
    clear = placement_rank(0.0049, 0.005, 0.0, True, 0.71, 2, 0.002, True)
    assert clear > at_rim > placement_rank(0.0, 0.005, 0.0, False, 1.0, 5, 0.0, True)


def _cross_index_and_middle(sim, hand):
    """``hand`` with the index spread to one side and the middle finger to the other (their
    proximal joints bent alike if need be): the two fingers pass through each other."""
    m = sim.model
    for ff_side in (0, 1):
        for bend in (None, 0.0, 0.6, 1.2):
            out = hand.copy()
            for a, side in ((6, ff_side), (10, 1 - ff_side)):  # FFJ4 and MFJ4 to opposite limits
                out[a] = m.jnt_range[m.actuator_trnid[a, 0], side]
            if bend is not None:
                out[7] = out[11] = bend  # FFJ3, MFJ3
            if sim.self_penetration(out) > 0.005:
                return out
    raise AssertionError("no crossing of the index and middle fingers collides")


def test_self_penetration_measures_fingers_inside_each_other(trained):
    sim, _, hand = _scene(trained)
    assert sim.self_penetration(hand) < 0.001  # an accepted contacts configuration
    assert sim.self_penetration(_cross_index_and_middle(sim, hand)) > 0.005
    deep = Placement(2, 0.0, 0.0, 1.0, self_penetration=0.01)
    moved = {"object_travel": 0.05, "progress": 0.03}
    assert failure_mode(_result(False, "timeout", 0.1, 1), deep, moved, EvaluateConfig()) == (
        "placement_penetrates"
    )


class _FixedPolicy:
    """A contact policy stand-in that proposes the given placements, in order."""

    def __init__(self, hands):
        self.hands = torch.as_tensor(np.asarray(hands), dtype=torch.float32)

    def sample(self, batch, generator=None):
        assert len(batch["points"]) == len(self.hands)
        return self.hands.clone()


def test_place_hand_rejects_fingers_inside_each_other(trained):
    sim, _, hand = _scene(trained)
    push = _shift_toward(sim, hand, 1.0)[:2] - hand[:2]  # toward the object: unit length
    goal = np.array([0.05 * push[0], 0.05 * push[1], 0.0], np.float32)
    off = _shift_toward(sim, hand, -0.02)  # clear of the object: only the fingers collide
    crossed = _cross_index_and_middle(sim, off).astype(np.float32).astype(np.float64)
    backed = _shift_toward(sim, hand, -0.025).astype(np.float32).astype(np.float64)

    def rank(h):  # place_hand's key without the fingers' penetration of each other
        touching, pen = sim.check_placement(h)
        cos = sim.push_alignment(h, goal[:2])
        return placement_rank(pen, 0.005, 0.0, False, cos, touching, sim.placement_gap(h))

    assert rank(crossed) > rank(backed)  # so only the self-penetration can rule it out
    policy = _FixedPolicy(np.stack([crossed, backed]))
    search = PlacementSearch(candidates=2, penetration_limit=0.005)
    out = place_hand(policy, sim, np.zeros((8, 3), np.float32), goal, search, torch.Generator())
    np.testing.assert_allclose(out, backed, atol=1e-6)


def test_max_tilt_is_the_largest_angle_from_the_rest_orientation():
    from stages.evaluate.diagnose import max_tilt

    def quat(axis, deg):
        h = np.radians(deg) / 2
        return np.concatenate([[np.cos(h)], np.sin(h) * np.asarray(axis, dtype=float)])

    upright = quat([0, 0, 1], 0.0)
    # turning about the vertical is no tilt; tipping 10 deg then 25 deg about x peaks at 25
    poses = [
        quat([0, 0, 1], 40.0),
        quat([1, 0, 0], 10.0),
        quat([1, 0, 0], 25.0),
        quat([1, 0, 0], 5.0),
    ]
    frames = {"observation.object_pose": np.array([np.r_[0, 0, 0.05, q] for q in poses])}
    assert abs(max_tilt(frames, upright) - 25.0) < 1e-6
    # relative to a rest pose lying on its side (90 deg about y), spinning about the world
    # vertical is no tilt of that pose, tipping it back upright is 90 deg
    side = quat([0, 1, 0], 90.0)
    spun = np.array([np.r_[0, 0, 0.05, _qmul(quat([0, 0, 1], a), side)] for a in (0, 30, 60)])
    assert max_tilt({"observation.object_pose": spun}, side) < 1e-6
    back = {"observation.object_pose": np.array([np.r_[0, 0, 0.05, upright]])}
    assert abs(max_tilt(back, side) - 90.0) < 1e-6


def _qmul(a, b):
    w1, v1, w2, v2 = a[0], a[1:], b[0], b[1:]
    return np.concatenate([[w1 * w2 - v1 @ v2], w1 * v2 + w2 * v1 + np.cross(v1, v2)])


def test_carry_ready_grades_fingers_then_thumb_pushes_and_ranks_them_so(tmp_path_factory):
    from stages.evaluate.policies import _carry_ready
    from stages.relocation.pinch import PinchFitter
    from stages.train.reader import grasp_configs
    from tests.stages.relocation.pinch import SECS, pinch_artifacts

    data = pinch_artifacts(tmp_path_factory)
    xml = object_dirs(sorted((data / "decompose").glob("shard-*")))["can_large"] / "object.xml"
    scene = scene_from_config(build_config(ContactsConfig, SECS["contacts"], "contacts"), xml)
    fitter = PinchFitter(PadProjector(scene, xml))
    hand = np.asarray(grasp_configs(sorted((data / "contacts").glob("shard-*")))[0].hand_q)
    assert fitter.pinch(hand).ok
    pads = fitter.proj.pads(hand)
    ahead = pads[-1, :2] - pads[:-1, :2][fitter.pinch_fingers(hand)].mean(axis=0)  # to thumb
    ahead /= np.linalg.norm(ahead)
    side = np.array([-ahead[1], ahead[0]])
    turn = next(t for t in (0.0, -0.3, 0.3) if wrist_turn_feasible(hand, t))
    assert _carry_ready(fitter, hand, ahead, turn) == 2  # the fingers push toward the thumb
    assert _carry_ready(fitter, hand, 0.05 * (ahead + 0.3 * side), turn) == 2  # within 45 deg
    assert _carry_ready(fitter, hand, -ahead, turn) == 1  # the thumb pushes
    assert _carry_ready(fitter, hand, side, turn) == 0  # a sideways carry is no pinch's
    assert _carry_ready(fitter, hand, np.zeros(2), turn) == 2  # no translation: any pinch
    away = hand.copy()
    away[2] += 0.03
    assert _carry_ready(fitter, away, ahead, turn) == 0  # off the wall: no pinch
    # a turn past the wrist's hinge limits rules the pinch out whichever way it pushes
    turns = np.concatenate([np.linspace(0.5, 6.0, 56), -np.linspace(0.5, 6.0, 56)])
    blocked = next(t for t in turns if not wrist_turn_feasible(hand, t))
    assert _carry_ready(fitter, hand, ahead, blocked) == 0
    assert _carry_ready(fitter, hand, -ahead, blocked) == 0
    # a fingers-push pinch beats a thumb-push one, which beats any placement without a pinch
    fingers, thumb, none = (placement_rank(0.0, 0.005, 0.0, g, 1.0, 3, 0.0) for g in (2, 1, 0))
    assert fingers > thumb > none
    assert placement_rank(0.004, 0.005, 0.0, 1, 0.0, 2, 0.003) > none
