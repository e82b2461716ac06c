"""Each evaluated method maps to the placement, models and inputs its name says."""

import numpy as np
import pytest
import torch

from pipeline.config import load_params
from stages.evaluate import methods, policies
from stages.evaluate.config import METHODS, EvaluateConfig
from stages.evaluate.methods import SPECS, observed_cloud, required_models
from stages.evaluate.open_loop import OpenLoopPlan, carried_pose
from stages.relocation.harness import Chunk, EvaluationError
from stages.sim.surface import ObjectSurface
from stages.train.config import DEXMOVE_VARIANTS, MODELS
from tests.stages.train.upstream import REPO

LEARNED = (
    "closed_loop",
    "open_loop",
    "wrist_only",
    "no_cross_finger",
    "no_shear",
    "heuristic_force",
    "no_desired_force",
    "no_tactile",
)


def test_the_table_says_which_models_and_inputs_each_method_uses():
    assert tuple(SPECS) == METHODS and set(EvaluateConfig().methods) <= set(METHODS)
    for m in LEARNED:  # the paper's chain and every baseline and ablation start alike
        s = SPECS[m]
        assert s.placement == "learned" and not s.scripted_closure, m
    assert SPECS["closed_loop"].models == ("contact", "dexmove", "tafonet")
    refine = SPECS["closed_loop+refine"]
    assert refine.placement == "refined" and refine.scripted_closure
    assert SPECS["no_cross_finger"].tafonet == "tafonet_no_cross"
    assert SPECS["no_shear"].tafonet == "tafonet_no_shear"
    assert SPECS["heuristic_force"].tafonet is None and SPECS["heuristic_force"].heuristic
    assert SPECS["wrist_only"].lock_fingers and SPECS["open_loop"].open_loop
    assert SPECS["no_desired_force"].models == ("contact", "dexmove_no_force")
    assert SPECS["no_tactile"].models == ("contact", "dexmove_no_tactile")
    for m in ("no_desired_force", "no_tactile"):  # the named model lacks the named input
        assert not DEXMOVE_VARIANTS[SPECS[m].dexmove]["use_desired_forces"]
    assert not DEXMOVE_VARIANTS["dexmove_no_tactile"]["tactile_history"]
    assert DEXMOVE_VARIANTS["dexmove_no_force"]["tactile_history"]
    assert SPECS["oracle_placement"].placement == "expert"
    assert SPECS["scripted"].models == ()
    assert set(required_models(list(SPECS))) <= set(MODELS)
    with pytest.raises(EvaluationError, match="unknown method 'teleport'"):
        required_models(["closed_loop", "teleport"])
    notes = methods.method_notes(["closed_loop", "closed_loop+refine"])
    assert "not the headline" in notes["closed_loop+refine"]


def test_each_oracle_ablation_is_its_learned_ablation_from_the_expert_placement():
    """oracle_<x> = <x>'s planner (models, force rule, fingers) from oracle_placement's
    placement; a disclosed diagnostic that no profile's default method list holds."""
    assert set(methods.ORACLE_ABLATIONS) == {
        "oracle_no_cross_finger",
        "oracle_no_shear",
        "oracle_heuristic_force",
        "oracle_no_desired_force",
        "oracle_no_tactile",
    }
    for m in methods.ORACLE_ABLATIONS:
        s, learned = SPECS[m], SPECS[m.removeprefix("oracle_")]
        assert s.placement == "expert" and not s.scripted_closure, m
        planner = ("dexmove", "tafonet", "heuristic", "lock_fingers", "open_loop")
        assert [getattr(s, k) for k in planner] == [getattr(learned, k) for k in planner], m
        assert s.models == learned.models[1:] and learned.models[0] == "contact", m
        assert "diagnostic" in methods.method_notes([m])[m], m
        assert m not in methods.DEFAULT_METHODS and m not in EvaluateConfig().methods, m
    oracle = SPECS["oracle_placement"]
    assert oracle.models == ("dexmove", "tafonet")  # the reference the diagnostics compare to
    assert SPECS["oracle_no_shear"].models == ("dexmove", "tafonet_no_shear")
    assert SPECS["oracle_no_cross_finger"].models == ("dexmove", "tafonet_no_cross")
    assert SPECS["oracle_heuristic_force"].models == ("dexmove",)
    assert SPECS["oracle_heuristic_force"].heuristic
    assert SPECS["oracle_no_desired_force"].models == ("dexmove_no_force",)
    assert SPECS["oracle_no_tactile"].models == ("dexmove_no_tactile",)
    for profile in ("default", "study", "full"):
        listed = load_params(REPO / "params.yaml", profile)["evaluate"]["methods"]
        assert not set(listed) & set(methods.ORACLE_ABLATIONS), profile


@pytest.mark.parametrize("profile", ["default", "study", "full"])
def test_every_profile_trains_the_models_its_methods_need(profile):
    params = load_params(REPO / "params.yaml", profile)
    train, evaluate = params["train"], params["evaluate"]
    need = required_models(evaluate["methods"])
    assert set(need) <= set(train["models"]), (profile, need, train["models"])
    assert train["num_shards"] == len(train["models"])
    assert evaluate["methods"][0] == "closed_loop"  # the headline row is the learned chain
    if profile != "default":
        assert {"no_desired_force", "no_tactile"} <= set(evaluate["methods"])


def test_the_observed_cloud_is_sampled_on_the_visual_mesh_with_noise(trained):
    from stages.decompose.reader import object_dirs

    d = object_dirs(sorted((trained / "decompose").glob("shard-*")))["box"]
    rest = np.array([0.5, 0.0, 0.2, 1.0, 0.0, 0.0, 0.0])
    exact = observed_cloud(d / "visual.obj", 64, rest, 0.1, 0.0, np.random.default_rng(3))
    noisy = observed_cloud(d / "visual.obj", 64, rest, 0.1, 0.004, np.random.default_rng(3))
    again = observed_cloud(d / "visual.obj", 64, rest, 0.1, 0.004, np.random.default_rng(3))
    other = observed_cloud(d / "visual.obj", 64, rest, 0.1, 0.004, np.random.default_rng(4))
    assert exact.shape == (64, 3) and np.array_equal(noisy, again)
    assert not np.array_equal(noisy, other)
    assert np.std(noisy - exact) == pytest.approx(0.004, rel=0.25)  # the noise param, per axis
    verts = ObjectSurface(d / "object.xml").vertices @ np.eye(3) + rest[:3] - [0, 0, 0.1]
    nearest = np.min(np.linalg.norm(exact[:, None] - verts[None], axis=-1), axis=1)
    assert np.median(nearest) > 1e-3  # not the collision hulls' vertices
    lo, hi = verts.min(axis=0), verts.max(axis=0)
    assert np.all(exact >= lo - 0.003) and np.all(exact <= hi + 0.003)  # on the object


def test_carried_pose_moves_the_object_rigidly_with_the_wrist():
    pose0 = np.array([0.5, 0.0, 0.3])
    wrist0 = np.array([0.4, 0.0, 0.2, 0.0, 0.0, 1.0])
    moved = carried_pose(pose0, wrist0, wrist0 + [0.05, 0.02, 0.0, 0.0, 0.0, 0.0])
    assert np.allclose(moved, [0.55, 0.02, 0.3], atol=1e-6)
    turned = carried_pose(pose0, wrist0, wrist0 + [0.0, 0.0, 0.0, 0.0, 0.0, np.pi / 2])
    assert np.allclose(turned, [0.4, 0.1, 0.3 + np.pi / 2], atol=1e-6)


class _Recorder:
    """A planner that moves the wrist 1 mm per frame and records what it was shown."""

    def __init__(self):
        self.seen = []

    def __call__(self, history, goal):
        self.seen.append([dict(f) for f in history])
        w = history[-1]["observation.wrist"]
        steps = np.arange(1, 5)[:, None] * np.array([0.001, 0, 0, 0, 0, 0])
        return Chunk(np.zeros((4, 2)) + len(history), w + steps)


def _frame(x):
    return {
        "observation.wrist": np.array([x, 0.0, 0.2, 0.0, 0.0, 0.0], np.float32),
        "observation.finger_joints": np.zeros(2, np.float32),
        "observation.object_pose_planar": np.array([x + 0.1, 0.0, 0.0], np.float32),
        "observation.force": np.full(5, 0.5, np.float32),
    }


def test_open_loop_plans_once_and_never_sees_a_measurement_after_the_start():
    inner = _Recorder()
    plan = OpenLoopPlan(inner, frames=10, replan_every=2)
    first = plan([_frame(0.0)], np.zeros(3))
    calls = len(inner.seen)
    assert calls == 5  # the whole horizon planned at the first call
    # imagined frames: the placement's forces held, the object carried with the wrist
    last = inner.seen[-1][-1]
    assert np.array_equal(last["observation.force"], _frame(0.0)["observation.force"])
    dx = last["observation.wrist"][0] - 0.0
    assert last["observation.object_pose_planar"][0] == pytest.approx(0.1 + dx, abs=1e-6)
    a = plan([_frame(0.0), _frame(0.3), _frame(0.7)], np.zeros(3))
    b = plan([_frame(0.0), _frame(-0.2), _frame(0.1)], np.zeros(3))
    assert len(inner.seen) == calls  # never re-planned
    assert np.array_equal(a.wrist, b.wrist) and np.array_equal(a.joints, b.joints)
    assert not np.array_equal(a.wrist, first.wrist)  # frame 2 of the plan, not frame 0


def test_learned_placement_is_one_sample_used_as_it_is(trained):
    from stages.policies import load_model
    from stages.train.reader import model_dirs

    policy = load_model(model_dirs(sorted((trained / "train").glob("shard-*")))["contact"])
    cloud = np.random.default_rng(0).normal(0.0, 0.03, (policy.config.n_points, 3))
    goal = np.array([0.05, 0.0, 0.3], np.float32)
    hand = policies.learned_placement(policy, cloud, goal, torch.Generator().manual_seed(5))
    batch = {
        "points": torch.as_tensor(cloud, dtype=torch.float32)[None],
        "goal": torch.as_tensor(goal)[None],
    }
    raw = policy.sample(batch, generator=torch.Generator().manual_seed(5)).numpy()[0]
    assert hand.shape == raw.shape and np.allclose(hand, raw)
