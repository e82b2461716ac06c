"""The held_states stage: contacts Parquet in, held-state libraries out, physics checked."""

import dataclasses

import mujoco
import numpy as np
import pytest

from pipeline.registry import ItemContext, ShardContext, UpstreamView
from stages.contacts.config import MODES  # the hold rows these tests read
from stages.held.scene import skill_scene
from stages.held.skills import SkillError
from stages.held.states import LibraryError
from stages.held_states.config import HeldStatesConfig
from stages.held_states.library import load_held_states, read_grasp_configs
from stages.held_states.simulate import disturbance_test
from stages.held_states.stage import HeldStates, HeldStatesInputError, plan_items
from tests.stages.sim.mcap.checks import check_episode


def write_contacts(path, grasps):
    """A contacts shard (the contacts stage's writer) with hold, grasp and push rows per grasp
    (the grasp rows' wrists 1 m off, so that a reader of the wrong mode shows)."""
    from stages.contacts.table import write_contacts as write

    cols = {
        k: [] for k in ("config_id", "object_id", "mode", "hand_q", "object_pose", "in_contact")
    }
    for object_id, g in grasps.items():
        for mode, offset in (("hold", 0), ("grasp", 250), ("push", 500)):
            cols["config_id"] += list(g.config_id + offset)
            cols["object_id"] += [object_id] * len(g.config_id)
            cols["mode"] += [mode] * len(g.config_id)
            cols["hand_q"] += list(g.hand_q + np.eye(g.hand_q.shape[1])[0] * (mode == "grasp"))
            cols["object_pose"] += list(g.object_pose)
            cols["in_contact"] += list(g.in_contact)
    n = len(cols["config_id"])
    rows = {k: np.asarray(v) for k, v in cols.items()}
    rows.update(
        finger_q=np.zeros((n, 22)),
        contact_point_obj=np.zeros((n, 5, 3)),
        contact_normal_obj=np.zeros((n, 5, 3)),
        surface_distance=np.zeros((n, 5)),
        pad_uv=np.zeros((n, 5, 2)),
        residual=np.zeros(n),
        iterations=np.zeros(n, np.int32),
        max_depth=np.zeros(n),
        closure_quality=np.zeros(n),
    )
    path.mkdir(parents=True)
    write(path, rows, {"n_action": 28, "n_joints": 22})
    return path


def test_reader_keeps_one_modes_rows_in_config_order(tmp_path, grasps):
    shard = write_contacts(tmp_path / "shard-00000", grasps)
    got = read_grasp_configs([shard])  # the hold mode's rows by default
    assert sorted(got) == sorted(grasps)
    for object_id, g in grasps.items():
        assert np.array_equal(got[object_id].config_id, g.config_id)
        assert np.allclose(got[object_id].hand_q, g.hand_q)
    other = read_grasp_configs([shard], "grasp")
    for object_id, g in grasps.items():
        assert np.array_equal(other[object_id].config_id, g.config_id + 250)
        assert np.allclose(other[object_id].hand_q[:, 0], g.hand_q[:, 0] + 1.0)
    assert read_grasp_configs([shard], "neither") == {}
    (tmp_path / "empty").mkdir()
    with pytest.raises(LibraryError, match="meta.json"):
        read_grasp_configs([tmp_path / "empty"])


def test_stored_states_are_lifted_held_and_survive_a_fresh_recheck(ball_run, decomposed, scene_cfg):
    cfg, items, attempts, stored = ball_run
    assert len(attempts) == 8 and len(stored) >= 6
    scene = skill_scene(scene_cfg, items[0].object_xml)
    rest_z = scene.object_rest_pose[2]
    for s in stored:
        assert s["object_pose"][2] - rest_z > 0.7 * 0.10  # lifted by the skill's 10 cm
        assert s["in_contact"].sum() >= 2 and s["finger_force"].max() > 0.5
        assert s["translation"].max() < cfg.disturbance.max_translation
    survived = [r["recheck_passed"] for r in attempts if r["stored"]]
    assert np.mean(survived) >= 0.95


def test_disturbance_test_fails_a_grasp_pushed_too_hard(ball_run, scene_cfg):
    cfg, items, _, stored = ball_run
    scene = skill_scene(scene_cfg, items[0].object_xml)
    data = mujoco.MjData(scene.model)
    hard = cfg.disturbance.__class__(force_scale=30.0 / (0.148 * 9.81) / 4)  # ~7.5 N pushes
    ok = disturbance_test(scene, data, stored[0]["state"], cfg.disturbance)
    bad = disturbance_test(scene, data, stored[0]["state"], hard)
    assert ok.passed and not bad.passed
    assert bad.translation.max() > ok.translation.max()


def test_stage_writes_libraries_and_counts(ball_run, tmp_path, decomposed, grasps):
    cfg = HeldStatesConfig(
        skills=("GraspBall", "PourMug"), grasp_source="contacts", max_attempts=2, chunk_size=2
    )
    contacts = write_contacts(tmp_path / "contacts" / "shard-00000", grasps)
    from stages.contacts.config import ContactsConfig

    upstream = {
        "decompose": UpstreamView("decompose", (decomposed[0],), ({},), None),
        "contacts": UpstreamView("contacts", (contacts,), ({},), ContactsConfig(modes=MODES)),
    }
    stage = HeldStates()
    items = stage.plan(cfg, upstream, tmp_path)
    assert [(i.skill, i.first_attempt) for i in items] == [("GraspBall", 0), ("PourMug", 0)]
    out = tmp_path / "out"
    out.mkdir()
    results = []
    for k, item in enumerate(items):
        ctx = ItemContext("held_states", cfg, k, k, out, upstream)
        results.append(stage.process(item, ctx))
    shard = stage.write_shard(
        results, ShardContext("held_states", cfg, 0, 1, (0, len(items)), out, upstream)
    )
    skills = shard.summary["skills"]
    assert skills["GraspBall"]["attempts"] == 2
    lib = load_held_states([out], "GraspBall")
    assert lib.size == skills["GraspBall"]["stored"] > 0 and lib.object_id == "ball"
    # the shard's first stored state's disturbance test as a valid Foxglove MCAP
    (name,) = shard.summary["mcap"]
    report = check_episode(
        out / name,
        require_topics=("/tf", "/contacts", "/fingers/force", "/object/displacement"),
        require_metadata=("skill", "config_id", "passed"),
    )
    assert report.metadata["episode"]["passed"] == "True"
    # six pushes of 0.5 s at 10 steps per frame
    steps = 6 * round(cfg.disturbance.seconds / 0.002)  # contacts timestep
    assert report.channels["/fingers/force"].message_count == steps // 10
    assert report.end_time == pytest.approx(steps * 0.002, abs=1e-6)
    metrics = stage.metrics([shard.summary])
    assert 0.0 <= metrics["PourMug"]["success_rate"] <= 1.0
    with pytest.raises(LibraryError, match="no held state for skill 'PickCan'"):
        load_held_states([out], "PickCan")


def test_bad_inputs_give_clear_errors(decomposed, grasps, scene_cfg):
    with pytest.raises(SkillError, match="unknown Task-A skill 'Juggle'.*valid skills"):
        HeldStatesConfig(skills=("Juggle",))
    cfg = HeldStatesConfig(skills=("PickStick",), objects={"PickStick": "brick"})
    with pytest.raises(HeldStatesInputError, match="lacks; decomposed objects"):
        plan_items(cfg, decomposed[1], grasps, scene_cfg)
    cfg = HeldStatesConfig(skills=("GraspBall",))
    with pytest.raises(HeldStatesInputError, match="no hold-mode configuration of 'ball'"):
        plan_items(cfg, decomposed[1], {"mug": grasps["mug"]}, scene_cfg)
    from stages.held_states.config import HeldStatesConfigError

    bad = r"held_states.contacts_mode: 'push' is not valid; valid values: 'hold', 'grasp'"
    with pytest.raises(HeldStatesConfigError, match=bad):
        HeldStatesConfig(contacts_mode="push")


def test_seed_skills_take_ik_seed_grasps_beside_the_contacts_ones(tmp_path, decomposed, grasps):
    from stages.contacts.config import ContactsConfig
    from stages.held_states.stage import seed_configs

    contacts = write_contacts(tmp_path / "contacts" / "shard-00000", grasps)
    upstream = {
        "decompose": UpstreamView("decompose", (decomposed[0],), ({},), None),
        "contacts": UpstreamView("contacts", (contacts,), ({},), ContactsConfig(modes=MODES)),
    }
    cfg = HeldStatesConfig(
        skills=("GraspBall", "PourMug"),
        grasp_source="contacts",
        seed_skills=("PourMug",),
        max_attempts=3,
        chunk_size=3,
    )
    ball, mug = HeldStates().plan(cfg, upstream, tmp_path)
    assert (ball.skill, ball.source, mug.skill, mug.source) == (
        "GraspBall", "contacts:hold", "PourMug", "ik_seed"
    )  # fmt: skip
    assert np.array_equal(ball.config_id, grasps["ball"].config_id[:3])
    assert np.array_equal(ball.free, ~grasps["ball"].in_contact[:3])  # contacts grasps wrap
    # the seeds a pure ik_seed run makes for the skill (same seed), used as they are
    pure = dataclasses.replace(cfg, grasp_source="ik_seed")
    seeds = seed_configs(pure, decomposed[1], ContactsConfig().scene)
    assert mug.free is None and np.array_equal(mug.config_id, [0, 1, 2])
    np.testing.assert_array_equal(mug.hand_q, seeds["mug"].hand_q[:3])
    with pytest.raises(SkillError, match="seed_skills: unknown skill 'Juggle'"):
        HeldStatesConfig(seed_skills=("Juggle",))


def test_a_contacts_mode_the_artifact_lacks_is_a_clear_error(tmp_path, decomposed, grasps):
    from stages.contacts.config import ContactsConfig

    contacts = write_contacts(tmp_path / "contacts" / "shard-00000", grasps)
    upstream = {
        "decompose": UpstreamView("decompose", (decomposed[0],), ({},), None),
        "contacts": UpstreamView(
            "contacts", (contacts,), ({},), ContactsConfig(modes=("push", "grasp"))
        ),
    }
    cfg = HeldStatesConfig(skills=("GraspBall",), grasp_source="contacts", max_attempts=2)
    lacks = r"contacts_mode='hold' but .*\['push', 'grasp'\]"
    with pytest.raises(HeldStatesInputError, match=lacks):
        HeldStates().plan(cfg, upstream, tmp_path)
    grasp = dataclasses.replace(cfg, contacts_mode="grasp")
    (item,) = HeldStates().plan(grasp, upstream, tmp_path)
    assert np.array_equal(item.config_id, grasps["ball"].config_id[:2] + 250)


def test_ik_seed_source_plans_seed_grasps_without_contacts_rows(decomposed, tmp_path):
    from stages.contacts.config import ContactsConfig

    cfg = HeldStatesConfig(grasp_source="ik_seed", skills=("PourMug",), max_attempts=3)
    upstream = {
        "decompose": UpstreamView("decompose", (decomposed[0],), ({},), None),
        "contacts": UpstreamView("contacts", (tmp_path,), ({},), ContactsConfig()),
    }
    (item,) = HeldStates().plan(cfg, upstream, tmp_path)
    assert item.object_id == "mug" and list(item.config_id) == [0, 1, 2]
    assert item.hand_q.shape == (3, 28) and np.all(np.isfinite(item.hand_q))
    again = HeldStates().plan(cfg, upstream, tmp_path)[0]
    assert np.array_equal(again.hand_q, item.hand_q)  # deterministic plan


def test_pick_can_ik_seeds_lift_the_heavy_can_and_hold_it(decomposed, scene_cfg, tmp_path):
    from stages.held_states.stage import run_attempts, seed_configs

    cfg = HeldStatesConfig(
        grasp_source="ik_seed", skills=("PickCan",), max_attempts=6, chunk_size=6
    )
    grasps = seed_configs(cfg, decomposed[1], scene_cfg)
    (item,) = plan_items(cfg, decomposed[1], grasps, scene_cfg)
    attempts, stored = run_attempts(cfg, item)
    assert len(stored) >= 3, [r["reason"] for r in attempts]
    scene = skill_scene(scene_cfg, item.object_xml)
    weight = 0.349 * 9.81
    for s in stored:
        assert s["object_pose"][2] - scene.object_rest_pose[2] > 0.07  # really lifted
        # the thumb pushes and at least two fingers push back, hard enough to carry 3.4 N
        assert s["in_contact"][4] and s["in_contact"][:4].sum() >= 2
        assert s["finger_force"].sum() > weight
    assert np.mean([r["recheck_passed"] for r in attempts if r["stored"]]) >= 0.95


def test_pick_stick_pinch_lifts_the_thin_stick_with_two_fingers_and_the_thumb(
    decomposed, scene_cfg
):
    from stages.held_states.stage import run_attempts, seed_configs

    cfg = HeldStatesConfig(
        grasp_source="ik_seed", skills=("PickStick",), max_attempts=6, chunk_size=6
    )
    grasps = seed_configs(cfg, decomposed[1], scene_cfg)
    (item,) = plan_items(cfg, decomposed[1], grasps, scene_cfg)
    attempts, stored = run_attempts(cfg, item)
    assert len(stored) >= 5, [r["reason"] for r in attempts]
    scene = skill_scene(scene_cfg, item.object_xml)
    weight = 0.0158 * 9.81
    for s in stored:
        assert s["object_pose"][2] - scene.object_rest_pose[2] > 0.07  # really lifted
        # ff and mf on the far side, the thumb on the near side: a real three-finger pinch
        assert s["in_contact"][4] and s["in_contact"][:2].all()
        assert not s["in_contact"][2:4].any()  # rf and lf are held open
        assert s["finger_force"][4] > weight and s["finger_force"].sum() > 5 * weight
        assert s["translation"].max() < cfg.disturbance.max_translation
        assert np.rad2deg(s["rotation"].max()) < cfg.disturbance.max_rotation_deg
    # the stick stays level in the pinch (its axis within 15 deg of horizontal)
    for s in stored:
        w, x, y, z = s["object_pose"][3:]
        axis_z = 2 * (x * z - w * y)  # z component of the body x axis
        assert abs(axis_z) < np.sin(np.deg2rad(15))
    assert all(r["recheck_passed"] for r in attempts if r["stored"])
