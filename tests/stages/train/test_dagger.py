"""DAgger for DexMove-Policy: the scripted expert takes over (stages/train/dagger.py)."""

import math

import numpy as np
import pytest

from pipeline.config import build_config
from stages.contacts.config import ContactsConfig
from stages.decompose.reader import object_dirs
from stages.relocation.carry import CarryPlanner, grasp_placement
from stages.relocation.contact import planar_yaw
from stages.relocation.harness import Chunk, Rollout, Simulation, Task, TaskSpec
from stages.relocation.scripted import PINCH_SQUEEZE
from stages.sim.scene_config import scene_from_config
from stages.synthesize.config import SynthesizeConfig
from stages.train.dagger import DaggerSettings, TakeoverPlanner, dagger_rollouts
from stages.train.data import SequenceArrays, dexmove_arrays
from stages.train.demos import Demos, DemoSettings, merge_demos, scripted_demos
from stages.train.reader import grasp_configs
from tests.stages.relocation.pinch import SECS as PINCH
from tests.stages.relocation.pinch import pinch_artifacts
from tests.stages.train.upstream import SECTIONS

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def can(tmp_path_factory):
    data = pinch_artifacts(tmp_path_factory)
    objects = object_dirs(sorted((data / "decompose").glob("shard-*")))
    contacts = build_config(ContactsConfig, PINCH["contacts"], "contacts")
    dirs = sorted((data / "contacts").glob("shard-*"))
    return objects, contacts, dirs


class _Drift:
    """A bad policy: holds the fingers open and drags the wrist sideways, away from the goal."""

    def __init__(self, hand: np.ndarray, step: float):
        self.hand, self.step, self.calls = np.asarray(hand, float), step, 0

    def __call__(self, history, goal):
        frames = []
        for _ in range(2):
            self.calls += 1
            w = self.hand[:6].copy()
            w[1] -= self.step * self.calls
            frames.append(w)
        return Chunk(np.repeat(self.hand[None, 6:], 2, axis=0), np.stack(frames))


def test_expert_takes_over_from_the_commanded_state_the_policy_left(can):
    objects, contacts, dirs = can
    scene = scene_from_config(contacts, objects["can_large"] / "object.xml")
    synth = SynthesizeConfig()
    sim = Simulation(scene, synth.fps, synth.contact_tolerance)
    rest = scene.object_rest_pose
    start = np.array([rest[0], rest[1], float(planar_yaw(rest[3:]))])
    goal = start + np.array([0.06, 0.0, math.radians(-40)])
    hand = grasp_placement(scene, grasp_configs(dirs), start, goal)
    expert = CarryPlanner(scene, hand, synth.fps, 2, PINCH_SQUEEZE)
    closed = expert.closed.copy()
    policy = _Drift(hand, 0.002)
    planner = TakeoverPlanner(policy, expert, 3)
    res = Rollout(sim, TaskSpec(max_time=2.0)).run(
        Task("can_large", "A", 1, goal, start), hand, planner
    )
    assert policy.calls == 6 and planner.takeover_frame == 6  # 3 re-plans of 2 frames
    action = res.frames["action"]
    # the expert goes on from the drifted wrist (one frame's closing: the wrist holds still)
    np.testing.assert_allclose(action[6, :6], action[5, :6], atol=1e-9)
    assert action[5, 1] == pytest.approx(hand[1] - 0.012)
    # ... and closes from the policy's open fingers to the pinch it would have closed to
    np.testing.assert_allclose(expert.closed, closed)
    np.testing.assert_allclose(action[6, 6:], closed, atol=1e-9)
    assert np.abs(action[5, 6:] - hand[6:]).max() < 1e-9
    assert res.success, res[:5]  # and recovers: the can still reaches its goal
    with pytest.raises(ValueError, match=">= 1 re-plan"):
        TakeoverPlanner(policy, expert, 0)


def test_windows_before_the_takeover_are_history_only():
    lengths = np.array([6, 5])
    n = int(lengths.sum())
    frames = {"x": np.arange(n, dtype=np.float32)}
    empty = SequenceArrays({"x": np.zeros(0, np.float32)}, np.zeros((0, 4), np.int64), np.zeros(0))
    all_ = merge_demos(empty, Demos(frames, lengths, 2), 2, 2)
    cut = merge_demos(empty, Demos(frames, lengths, 2, np.array([3, 0])), 2, 2)
    assert len(all_.windows) == 5 + 4 and len(cut.windows) == 2 + 4
    current = cut.windows[:, 1]  # history 2: column 1 is the current frame
    assert sorted(current[:2]) == [3, 4] and sorted(current[2:]) == [6, 7, 8, 9]
    assert cut.windows[:2, 0].min() == 2  # the policy's frame before the takeover is history


def test_dagger_rollouts_are_expert_finished_successes_of_the_policy(can):
    from dataclasses import replace

    from pipeline.config import build_config as _b
    from stages.train.config import TrainStageConfig
    from stages.train.stage import build_model

    objects, contacts, dirs = can
    synth = build_config(SynthesizeConfig, SECTIONS["synthesize"], "synthesize")
    cfg = _b(TrainStageConfig, SECTIONS["train"], "train")
    cfg = replace(cfg, history=2, future=2)
    scene = scene_from_config(contacts, objects["can_large"] / "object.xml")
    policy = build_model("dexmove", cfg, contacts.hand, scene.hand_pos)  # untrained: it drifts
    shown = scripted_demos(objects, contacts, dirs, synth, (), DemoSettings(2, 0))
    empty = SequenceArrays(
        {k: np.zeros((0, *v.shape[1:]), v.dtype) for k, v in shown.frames.items()},
        np.zeros((0, 4), np.int64),
        np.zeros(0, np.int64),
    )
    policy.fit_normalization(dexmove_arrays(merge_demos(empty, shown, 2, 2), 2))
    out = dagger_rollouts(policy, objects, contacts, dirs, synth, (), DaggerSettings(4, 0, 1.0, 3))
    assert out.tried == 4 and 1 <= len(out.lengths) <= 4
    assert np.all((out.first >= 2) & (out.first <= 6) & (out.first % 2 == 0))
    n = int(out.lengths.sum())
    assert all(len(v) == n for v in out.frames.values())
    starts = np.cumsum(out.lengths) - out.lengths
    last = starts + out.lengths - 1
    pose, goal = out.frames["observation.object_pose_planar"], out.frames["observation.goal_pose"]
    assert np.all(np.hypot(*(goal[last, :2] - pose[last, :2]).T) < 0.02)  # kept: successes
    again = dagger_rollouts(
        policy, objects, contacts, dirs, synth, (), DaggerSettings(4, 0, 1.0, 3)
    )
    np.testing.assert_array_equal(again.first, out.first)
    np.testing.assert_array_equal(
        again.frames["observation.wrist"], out.frames["observation.wrist"]
    )
    assert (
        dagger_rollouts(
            policy, objects, contacts, dirs, synth, ("can_large",), DaggerSettings(4, 0, 1.0, 3)
        ).tried
        == 0
    )
    with pytest.raises(ValueError, match="dagger_takeover"):
        dagger_rollouts(policy, objects, contacts, dirs, synth, (), DaggerSettings(4, 0, 1.0, 0))
