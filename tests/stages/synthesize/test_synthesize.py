"""The synthesize stage: pushes, labels, storage, sharding and bad inputs."""

import numpy as np
import pytest

from pipeline import artifacts
from pipeline.errors import ArtifactError, UsageError
from pipeline.runner import load_configs, load_upstream, stage_params_hash
from stages.datasets import EpisodeDataset
from stages.decompose.reader import object_dirs
from stages.sim.scene_config import scene_from_config
from stages.synthesize.config import SynthesizeConfig
from stages.synthesize.labels import non_slip_tips, rot_z
from stages.synthesize.push import PushSimulator, planar_yaw, push_direction
from stages.synthesize.reader import push_configs
from tests.stages.datasets.lerobot_layout import layout_problems
from tests.stages.sim.mcap.checks import check_episode

from .conftest import run, sections


def upstream_views(data, secs):
    configs = load_configs(secs, ["decompose", "contacts", "synthesize"])
    return {
        n: load_upstream(n, configs[n], data, stage_params_hash(n, configs))
        for n in ("decompose", "contacts")
    }, configs


def simulator(data, secs, contact):
    views, configs = upstream_views(data, secs)
    xml = object_dirs(views["decompose"].shard_dirs)[contact.object_id] / "object.xml"
    scene = scene_from_config(configs["contacts"], xml)
    return PushSimulator(scene, configs["synthesize"])


def test_non_slip_formula_is_a_planar_rigid_motion():
    rng = np.random.default_rng(0)
    tip0 = rng.normal(size=(5, 3))
    yaw = np.linspace(0.3, 1.2, 7)
    obj = np.column_stack([np.linspace(0, 1, 7), np.linspace(2, 0, 7), np.full(7, 0.4)])
    tips = non_slip_tips(tip0, obj, yaw)
    rel0 = tip0 - obj[0]
    for t in range(7):
        expect = obj[t] + rel0 @ rot_z(yaw[t] - yaw[0]).T
        np.testing.assert_allclose(tips[t], expect, atol=1e-12)
        # distances between fingertips are preserved (rigid)
        np.testing.assert_allclose(
            np.linalg.norm(tips[t] - tips[t, :1], axis=1),
            np.linalg.norm(tip0 - tip0[:1], axis=1),
            atol=1e-12,
        )


def test_episodes_follow_physics_and_labels_are_consistent(upstream, tmp_path):
    secs = sections()
    (rep,) = run("synthesize", upstream, secs)
    ds = EpisodeDataset([rep.path])
    assert ds.num_episodes >= 2, rep.manifest["counts"]
    eps = ds.episodes()
    # a LeRobot v3.0 root: stable ids beside LeRobot's positional episode_index
    assert layout_problems(rep.path) == []
    assert ds.info["robot_type"] == "dexforge_hand" and ds.info["stage"] == "synthesize"
    assert len(set(eps["episode_id"])) == ds.num_episodes
    tasks = [t[0] for t in eps["tasks"]]
    assert tasks == [f"push {o} to the goal pose" for o in eps["object_id"]]
    cfg = SynthesizeConfig(**{k: v for k, v in secs["synthesize"].items()})
    for i, ep in enumerate(ds):
        force, contact = ep["observation.force"], ep["observation.contact"]
        assert np.all(force >= 0) and np.all(force[contact == 0] == 0)
        # the object really moved along the push, as far as the hand travelled (x min_follow)
        planar = ep["observation.object_pose_planar"]
        direction = np.array([eps["direction_x"][i], eps["direction_y"][i]])
        assert (planar[-1, :2] - planar[0, :2]) @ direction > cfg.min_follow * cfg.distance * 0.9
        # it stayed upright and on the table
        z = ep["observation.object_pose"][:, 2]
        assert np.all(np.abs(z - z[0]) < 0.01)
        # IK reached the (non-slip, augmented) targets, contact fingers touch the object
        assert eps["ik_error_max"][i] < 0.005
        assert ep["observation.tactile"].shape[1:] == (5, 33, 4)
        assert contact.any(axis=0).any()
        tactile = ep["observation.tactile"]
        assert np.all(tactile[..., 0] >= 0)
        np.testing.assert_array_equal(tactile[..., 3] == 1, tactile[..., 0] > 0)
    # sigma = 0 and sigma > 0 episodes of one configuration: the inward-perturbed fingers press
    # harder (force proxy grows with the perturbation)
    sig = eps["augmentation_sigma"]
    assert set(np.unique(sig)) == set(cfg.augment_sigmas)
    summary = rep.manifest["summary"]["per_object"]
    assert sum(v["configs"] for v in summary.values()) == rep.manifest["counts"]["configs"]
    mcaps = list((rep.path / "mcap").glob("*.mcap"))
    assert len(mcaps) == 1
    report = check_episode(mcaps[0])
    assert report.message_count > 0


def test_inward_perturbation_increases_force(data):
    from stages.ik.hand import hand_ik_problem
    from stages.sim.tactile import TactilePads
    from stages.synthesize.labels import label_push

    secs = sections()
    views, configs = upstream_views(data, secs)
    cfg = configs["synthesize"]
    for contact in push_configs(views, cfg):
        sim = simulator(data, secs, contact)
        rng = np.random.default_rng(1)
        res = sim.simulate(contact, push_direction(contact, 0.0, rng))
        if res.accepted:
            break
    else:
        pytest.fail("no accepted push among the fixture's configurations")
    ik = hand_ik_problem(sim.scene, cfg)
    pads = TactilePads(sim.scene)
    base, pushed = label_push(
        sim, pads, ik, contact, res.frames, (0.0, 0.002), np.random.default_rng(3), 80
    )
    c = np.asarray(contact.in_contact, bool)
    deeper = c & (pushed.delta > 0.0005)
    shallower = c & (pushed.delta < -0.0005)
    if deeper.any():
        assert pushed.force[:, deeper].mean() > base.force[:, deeper].mean()
    if shallower.any():
        assert pushed.force[:, shallower].mean() <= base.force[:, shallower].mean() + 1e-9
    assert deeper.any() or shallower.any()
    # the simulated pads followed the non-slip prediction within the slip tolerance
    obj = res.frames["object_pose"]
    pred = non_slip_tips(res.frames["pad_pos"][0], obj[:, :3], planar_yaw(obj[:, 3:]))
    drift = np.linalg.norm(pred - res.frames["pad_pos"], axis=2)[:, c]
    assert drift.max() < cfg.slip_tolerance + 1e-6


def test_pulling_away_is_rejected(data):
    secs = sections()
    views, configs = upstream_views(data, secs)
    contact = push_configs(views, configs["synthesize"])[0]
    sim = simulator(data, secs, contact)
    inward = push_direction(contact, 0.0, np.random.default_rng(0))
    res = sim.simulate(contact, -inward)
    assert not res.accepted
    assert res.reason in {"lost_contact", "no_contact", "left_behind", "slip"}
    assert res.frames is None


@pytest.mark.slow
def test_one_shard_equals_three_shards_and_reruns_are_identical(data, tmp_path):
    (one,) = run("synthesize", data, sections(num_shards=1))
    three = run("synthesize", data, sections(num_shards=3), force=True)
    ds1 = EpisodeDataset([one.path])
    # the 1-shard run was replaced by the 3-shard run in place; compare with a fresh 1-shard copy
    ds3 = EpisodeDataset([r.path for r in three])
    again = tmp_path / "again"
    import shutil

    shutil.copytree(data, again, ignore=shutil.ignore_patterns("synthesize"))
    (fresh,) = run("synthesize", again, sections(num_shards=1))
    ds1 = EpisodeDataset([fresh.path])
    assert ds1.num_episodes == ds3.num_episodes > 0
    for name in ds1.features:
        np.testing.assert_array_equal(ds1.frames(name), ds3.frames(name), err_msg=name)
    e1, e3 = ds1.episodes(), ds3.episodes()
    for key in e1:
        if key in ("dataset_from_index", "dataset_to_index"):
            continue
        assert list(e1[key]) == list(e3[key]), key
    assert one.manifest["counts"]["episodes"] == ds1.num_episodes


def test_bad_inputs_write_nothing(data):
    secs = sections()
    with pytest.raises(UsageError, match="shard 7 is out of range"):
        run("synthesize", data, secs, shard=7)
    contacts_file = next((data / "contacts").glob("shard-*/contacts.parquet"))
    contacts_file.write_bytes(contacts_file.read_bytes()[:-10])
    with pytest.raises(ArtifactError, match="contacts.parquet"):
        run("synthesize", data, secs)
    for p in (data / "contacts").glob("shard-*"):
        artifacts.shutil.rmtree(p)
    with pytest.raises(ArtifactError, match="upstream artifact missing"):
        run("synthesize", data, secs)
    assert not (data / "synthesize").exists() or not list((data / "synthesize").glob("shard-*"))


def test_yaw_controls_turn_the_wrist_about_the_object(data):
    from stages.ik.hand import wrist_pose

    secs = sections()
    views, configs = upstream_views(data, secs)
    contact = push_configs(views, configs["synthesize"])[0]
    sim = simulator(data, secs, contact)
    ctrl0 = sim._start(contact)
    d = np.array([1.0, 0.0])
    straight = sim.controls(ctrl0, d)
    np.testing.assert_allclose(sim.controls(ctrl0, d, 0.0, contact), straight)
    turned = sim.controls(ctrl0, d, 0.4, contact)
    act = sim.scene.actuator_ids[:6]
    rot0, pos0 = wrist_pose(sim.scene, contact.hand_q[None, :6])
    rot1, pos1 = wrist_pose(sim.scene, turned[-1, act][None])
    # the final wrist is the start wrist turned by 0.4 rad about the object's vertical axis
    np.testing.assert_allclose(rot1[0], rot_z(0.4) @ rot0[0], atol=1e-9)
    pivot = contact.object_pose[:3] + np.array([sim.cfg.press_depth + sim.cfg.distance, 0, 0])
    expect = pivot + rot_z(0.4) @ (pos0[0] - contact.object_pose[:3])
    np.testing.assert_allclose(pos1[0], expect, atol=1e-9)
    # no jumps in the commanded angles (unwrapped) and settle phase unchanged
    assert np.abs(np.diff(turned[:, act[3:]], axis=0)).max() < 0.01
    np.testing.assert_allclose(turned[: sim.n_settle], straight[: sim.n_settle], atol=1e-9)
