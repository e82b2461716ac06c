"""Harness sanity check: replaying a training push from its own start must reach its end."""

import numpy as np
import pytest

from pipeline.config import build_config
from stages.contacts.config import ContactsConfig
from stages.contacts.reader import read_contacts, to_numpy
from stages.datasets import EpisodeDataset
from stages.decompose.reader import object_dirs
from stages.evaluate.config import EvaluateConfig
from stages.relocation.harness import Rollout, Simulation, Task
from stages.relocation.planners import library_from_sequences, make_planner
from stages.sim.scene_config import scene_from_config
from stages.synthesize.config import SynthesizeConfig
from tests.stages.train.upstream import SECTIONS

pytestmark = pytest.mark.slow

_KEYS = (
    "observation.object_pose_planar",
    "observation.goal_pose",
    "observation.wrist",
    "observation.finger_joints",
)


def test_oracle_replay_of_a_training_push_reaches_its_final_pose(trained):
    contacts = build_config(ContactsConfig, SECTIONS["contacts"], "contacts")
    synth = build_config(SynthesizeConfig, SECTIONS["synthesize"], "synthesize")
    cfg = EvaluateConfig(max_time=1.0).task_spec()
    ds = EpisodeDataset(sorted((trained / "synthesize").glob("shard-*")))
    meta = ds.episodes()
    lengths = meta["length"].astype(int)
    starts = np.cumsum(lengths) - lengths
    table = read_contacts(sorted((trained / "contacts").glob("shard-*")))
    row = {int(c): i for i, c in enumerate(to_numpy(table, "config_id"))}
    hand_q = to_numpy(table, "hand_q")
    objects = object_dirs(sorted((trained / "decompose").glob("shard-*")))
    frames = {k: ds.frames(k) for k in _KEYS}
    results = []
    for e in range(0, ds.num_episodes, len(synth.augment_sigmas))[:4]:  # unaugmented episodes
        obj = str(meta["object_id"][e])
        scene = scene_from_config(contacts, objects[obj] / "object.xml")
        sim = Simulation(scene, synth.fps, synth.contact_tolerance)
        sl = slice(int(starts[e]), int(starts[e] + lengths[e]))
        library = library_from_sequences({k: v[sl] for k, v in frames.items()}, [lengths[e]])
        planar = frames["observation.object_pose_planar"][sl]
        hand = hand_q[row[int(meta["config_id"][e])]].astype(np.float64)
        plan = make_planner("open_loop", {}, library, library.goals[0], hand[6:], 0.0, None)
        task = Task(obj, "A", 0, planar[-1].astype(np.float64), planar[0].astype(np.float64))
        res = Rollout(sim, cfg).run(task, hand, plan)
        moved = np.linalg.norm(res.frames["observation.object_pose_planar"][-1, :2] - planar[0, :2])
        results.append((res.success, res.position_error, moved))
    assert results, "the tiny upstream has no synthesized episodes"
    # the replay pushes the object as far as the data did and ends at its recorded final pose
    assert sum(ok for ok, _, _ in results) >= max(1, len(results) - 1), results
    travel = np.linalg.norm(planar[-1, :2] - planar[0, :2])
    assert travel > 0.02 and all(m > 0.02 for _, _, m in results), results


def test_guarded_approach_brings_a_backed_off_hand_into_contact(trained):
    contacts = build_config(ContactsConfig, SECTIONS["contacts"], "contacts")
    synth = build_config(SynthesizeConfig, SECTIONS["synthesize"], "synthesize")
    table = read_contacts(sorted((trained / "contacts").glob("shard-*")))
    objects = object_dirs(sorted((trained / "decompose").glob("shard-*")))
    obj = table.column("object_id").to_pylist()[0]
    scene = scene_from_config(contacts, objects[obj] / "object.xml")
    sim = Simulation(scene, synth.fps, synth.contact_tolerance)
    hand = to_numpy(table, "hand_q")[0].astype(np.float64)
    assert sim.placement_gap(hand) < 0.005  # a contacts configuration touches its object
    d = sim._pose_hand(hand)
    tip = d.xpos[scene.tip_body_ids[int(np.argmin(sim.tip_distances(d)))], :2]
    toward = scene.object_rest_pose[:2] - tip  # nearest fingertip -> object centre
    away = hand.copy()
    away[:2] -= 0.03 * toward / np.linalg.norm(toward)
    gap = sim.placement_gap(away)
    came = sim.approach(away, 0.1, 0.005)
    assert gap > 0.01 and sim.placement_gap(came) < 0.005
    assert sim.check_placement(came)[1] <= 0.005 + 1e-9
    np.testing.assert_array_equal(sim.approach(away, 0.0, 0.005), away)
