"""Scripted closed-loop demonstrations for DexMove-Policy (stages/train/demos.py)."""

import numpy as np
import pytest

from pipeline.config import build_config
from stages.contacts.config import ContactsConfig
from stages.decompose.reader import object_dirs
from stages.synthesize.config import SynthesizeConfig
from stages.train.data import load_sequences
from stages.train.demos import DemoSettings, merge_demos, scripted_demos
from stages.train.expert import expert_placements
from stages.train.reader import grasp_configs, held_out
from tests.stages.relocation.pinch import SECS as PINCH
from tests.stages.relocation.pinch import pinch_artifacts
from tests.stages.train.upstream import SECTIONS


def _demos(upstream, per_object=3, heldout=("box",)):
    contacts = build_config(ContactsConfig, SECTIONS["contacts"], "contacts")
    synth = build_config(SynthesizeConfig, SECTIONS["synthesize"], "synthesize")
    objects = object_dirs(sorted((upstream / "decompose").glob("shard-*")))
    contacts_dirs = sorted((upstream / "contacts").glob("shard-*"))
    return scripted_demos(
        objects, contacts, contacts_dirs, synth, heldout, DemoSettings(per_object, seed=0)
    )


def test_demonstrations_are_successful_commanded_relocations_of_training_objects(upstream):
    demos = _demos(upstream)
    assert demos.tried == 3 * 2  # can_small and book; the held-out box never
    assert len(demos.lengths) <= demos.tried
    n = int(demos.lengths.sum())
    assert all(len(v) == n for v in demos.frames.values())
    assert n > 0  # 2 of 6 succeed on these tiny artifacts
    if n:
        starts = np.cumsum(demos.lengths) - demos.lengths
        last = starts + demos.lengths - 1
        pose, goal = (
            demos.frames["observation.object_pose_planar"],
            demos.frames["observation.goal_pose"],
        )
        # a kept demonstration ends at its success frame: within 2 cm of its (constant) goal
        assert np.all(np.hypot(*(goal[last, :2] - pose[last, :2]).T) < 0.02)
        assert np.all(goal[starts] == goal[last])
        # hand states are the commanded targets: they move between frames
        wrist = demos.frames["observation.wrist"]
        assert np.abs(wrist[last] - wrist[starts]).max() > 1e-3
    again = _demos(upstream)
    np.testing.assert_array_equal(again.lengths, demos.lengths)


def test_merge_appends_windows_inside_the_demonstrations(upstream):
    shards = sorted((upstream / "synthesize").glob("shard-*"))
    seq = load_sequences(shards, ["box"], 2, 2)
    demos = _demos(upstream, per_object=4)
    merged = merge_demos(seq, demos, 2, 2)
    n0 = len(seq.frames["observation.wrist"])
    extra = int(np.sum(np.maximum(demos.lengths - 1, 0)))
    assert len(merged.windows) == len(seq.windows) + extra
    assert merged.windows[len(seq.windows) :].min(initial=n0) >= n0
    assert np.all(merged.episode[len(seq.windows) :] == -1)


@pytest.mark.slow
def test_expert_placements_and_demos_use_the_pinch_where_the_object_has_one(tmp_path_factory):
    data = pinch_artifacts(tmp_path_factory)
    contacts = build_config(ContactsConfig, PINCH["contacts"], "contacts")
    objects = object_dirs(sorted((data / "decompose").glob("shard-*")))
    contacts_dirs = sorted((data / "contacts").glob("shard-*"))
    n_grasps = len(grasp_configs(contacts_dirs))
    placed = expert_placements(objects, contacts, contacts_dirs, (), 3, 16, seed=0)
    assert placed.objects == ("can_large",)
    assert placed.points.shape == (3 * n_grasps, 16, 3) and placed.hand.shape == (3 * n_grasps, 28)
    dist = np.hypot(placed.goal[:, 0], placed.goal[:, 1])
    assert np.all((dist >= 0.05 - 1e-6) & (dist <= 0.09 + 1e-6))
    # the whole grasp turned about the can's axis: finger joints as in a configuration
    joints = np.stack([c.hand_q[6:] for c in grasp_configs(contacts_dirs)])
    assert np.abs(placed.hand[:, None, 6:] - joints[None]).min(axis=1).max() < 1e-5
    assert (
        expert_placements(objects, contacts, contacts_dirs, ("can_large",), 3, 16, 0).objects == ()
    )
    synth = build_config(SynthesizeConfig, SECTIONS["synthesize"], "synthesize")
    demos = scripted_demos(objects, contacts, contacts_dirs, synth, (), DemoSettings(6, seed=0))
    assert demos.tried == 6 and len(demos.lengths) >= 4  # the pinch carries most of them
    joints = demos.frames["observation.finger_joints"]
    first = np.cumsum(demos.lengths) - demos.lengths
    assert np.abs(joints[first + 4] - joints[first]).max() > 0.04  # the fingers squeeze first


@pytest.mark.slow
def test_fitted_demonstrations_start_from_pinch_fitted_placements(tmp_path_factory):
    from stages.relocation.harness import Simulation
    from stages.relocation.pinch import PinchFitter
    from stages.relocation.placement import PadProjector
    from stages.train.demos import fitted_placement

    data = pinch_artifacts(tmp_path_factory)
    contacts = build_config(ContactsConfig, PINCH["contacts"], "contacts")
    synth = build_config(SynthesizeConfig, SECTIONS["synthesize"], "synthesize")
    objects = object_dirs(sorted((data / "decompose").glob("shard-*")))
    contacts_dirs = sorted((data / "contacts").glob("shard-*"))
    xml = objects["can_large"] / "object.xml"
    from stages.sim.scene_config import scene_from_config

    sim = Simulation(scene_from_config(contacts, xml), synth.fps, synth.contact_tolerance)
    hand = np.asarray(grasp_configs(contacts_dirs)[0].hand_q, dtype=np.float64)
    goal = np.array([0.06, 0.0, 0.3])
    made = [fitted_placement(sim, xml, hand, goal, np.random.default_rng(s)) for s in range(4)]
    fitter = PinchFitter(PadProjector(sim.scene, xml))
    ok = [h for h in made if h is not None]
    assert ok and all(fitter.pinch(h).ok for h in ok)
    assert all(sim.check_placement(h)[1] <= 0.005 for h in ok)
    assert all(sim.self_penetration(h) <= 0.005 for h in ok)  # no finger inside another
    assert all(np.abs(h - hand).max() > 1e-3 for h in ok)  # not the expert's own placement
    again = fitted_placement(sim, xml, hand, goal, np.random.default_rng(0))
    assert (again is None) == (made[0] is None)
    assert again is None or np.array_equal(again, made[0])
    # every 2nd demonstration of the pinch object starts from such a placement
    starts = []
    for every in (0, 2):
        demos = scripted_demos(
            objects, contacts, contacts_dirs, synth, (), DemoSettings(4, 0, fitted_every=every)
        )
        assert demos.tried == 4 and len(demos.lengths) >= 2
        first = np.cumsum(demos.lengths) - demos.lengths
        starts.append(demos.frames["observation.finger_joints"][first])
    plain, fitted = starts
    gap = np.abs(fitted[:, None] - plain[None]).max(axis=2).min(axis=1)  # to the nearest plain
    assert gap.max() > 1e-3  # some start from a placement the expert never makes


@pytest.mark.slow
def test_demonstrations_from_each_grasp_configuration_cover_the_policys_placements(
    tmp_path_factory,
):
    """``start_grasps='each'``: pinch demonstrations start from every grasp configuration of
    the object in turn (the placements the contact-building policy learns), not only from
    the expert's choice."""
    data = pinch_artifacts(tmp_path_factory)
    contacts = build_config(ContactsConfig, PINCH["contacts"], "contacts")
    synth = build_config(SynthesizeConfig, SECTIONS["synthesize"], "synthesize")
    objects = object_dirs(sorted((data / "decompose").glob("shard-*")))
    contacts_dirs = sorted((data / "contacts").glob("shard-*"))
    configs = grasp_configs(contacts_dirs)
    joints = np.stack([c.hand_q[6:] for c in configs])
    distinct = np.unique(np.round(joints, 3), axis=0)
    assert len(distinct) >= 2  # the fixture has a thumb + index and a thumb + index + ring pinch
    n = 3 * len(configs)  # every yaw bin from every configuration
    used = {}
    for choice in ("best", "each"):
        demos = scripted_demos(
            objects, contacts, contacts_dirs, synth, (), DemoSettings(n, 0, start_grasps=choice)
        )
        assert demos.tried == n and len(demos.lengths) > 0
        first = np.cumsum(demos.lengths) - demos.lengths
        start = demos.frames["observation.finger_joints"][first]  # the measured placement
        nearest = np.abs(start[:, None] - joints[None]).max(axis=2)  # (demos, configs)
        assert np.all(nearest.min(axis=1) < 0.05)  # each starts from some configuration
        used[choice] = {tuple(np.round(joints[k], 3)) for k in nearest.argmin(axis=1)}
    assert len(used["best"]) == 1  # the expert always takes the same one
    assert len(used["each"]) >= 2


@pytest.mark.slow
def test_expert_placements_from_the_experts_choice_are_the_demonstrations_starts(
    tmp_path_factory,
):
    """``grasp_choice='best'``: every expert placement is the grasp the scripted expert (and so
    every pinch demonstration) takes for that goal, out of all the object's configurations;
    ``each`` spreads them over every configuration."""
    from stages.relocation.carry import grasp_placement
    from stages.relocation.contact import planar_yaw
    from stages.relocation.geometry import goal_offset
    from stages.relocation.harness import TaskSpec, sample_goal
    from stages.sim.scene_config import scene_from_config
    from stages.train.streams import stream_rng

    data = pinch_artifacts(tmp_path_factory)
    contacts = build_config(ContactsConfig, PINCH["contacts"], "contacts")
    objects = object_dirs(sorted((data / "decompose").glob("shard-*")))
    contacts_dirs = sorted((data / "contacts").glob("shard-*"))
    configs = grasp_configs(contacts_dirs)
    n = len(configs)
    each = expert_placements(objects, contacts, contacts_dirs, (), 3, 16, seed=0)
    best = expert_placements(objects, contacts, contacts_dirs, (), 3, 16, 0, grasp_choice="best")
    assert best.hand.shape == each.hand.shape == (3 * n, 28)
    np.testing.assert_array_equal(best.goal, each.goal)  # the same goals

    def kinds(hands):
        return len(np.unique(np.round(hands[:, 6:], 3), axis=0))

    assert kinds(best.hand) < kinds(each.hand)
    # each one is the expert's own placement for its goal
    scene = scene_from_config(contacts, objects["can_large"] / "object.xml")
    rest = scene.object_rest_pose
    start = np.array([rest[0], rest[1], float(planar_yaw(rest[3:]))])
    spec = TaskSpec()
    for k in range(0, 3 * n, max(1, n // 2)):
        goal = sample_goal(start, k % spec.n_bins, spec, stream_rng(0, "expert.goal", k))
        np.testing.assert_allclose(goal_offset(start, goal)[0], best.goal[k], atol=1e-6)
        want = grasp_placement(scene, configs, start, goal)
        np.testing.assert_allclose(best.hand[k], want, atol=1e-5)


def _same(a, b):
    assert a.tried == b.tried
    np.testing.assert_array_equal(a.lengths, b.lengths)
    assert sorted(a.frames) == sorted(b.frames)
    for k, v in a.frames.items():
        assert v.dtype == b.frames[k].dtype
        np.testing.assert_array_equal(v, b.frames[k])


def test_demonstrations_made_object_by_object_merge_into_one_pass(upstream):
    from stages.train.demos import merge_demos_parts

    whole = _demos(upstream, heldout=())
    objects = object_dirs(sorted((upstream / "decompose").glob("shard-*")))
    contacts = build_config(ContactsConfig, SECTIONS["contacts"], "contacts")
    synth = build_config(SynthesizeConfig, SECTIONS["synthesize"], "synthesize")
    contacts_dirs = sorted((upstream / "contacts").glob("shard-*"))
    parts = [
        scripted_demos({o: objects[o]}, contacts, contacts_dirs, synth, (), DemoSettings(3, seed=0))
        for o in sorted(objects)
    ]
    assert [len(p.lengths) for p in parts].count(0) >= 1  # an object without a kept rollout
    _same(merge_demos_parts(parts), whole)


def test_shards_computing_the_demonstrations_side_by_side_share_them(upstream, tmp_path):
    import dataclasses
    import threading

    from stages.train.demos import dexmove_demos
    from tests.stages.train.test_stage import _views

    cfg, views = _views(upstream)
    cfg = dataclasses.replace(
        cfg, dexmove=dataclasses.replace(cfg.dexmove, demos_per_object=2, demo_max_time=0.5)
    )
    alone = dexmove_demos(cfg, views, None)
    got = [None, None]

    def shard(i):
        got[i] = dexmove_demos(cfg, views, tmp_path)

    threads = [threading.Thread(target=shard, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for g in got:
        _same(g, alone)
    (key_dir,) = [p for p in (tmp_path / "demos").iterdir() if p.is_dir()]
    trained = [
        o for o in sorted(object_dirs(views["decompose"].shard_dirs)) if o not in held_out(views)
    ]
    assert sorted(p.stem for p in key_dir.glob("*.npz")) == trained  # each object made once
