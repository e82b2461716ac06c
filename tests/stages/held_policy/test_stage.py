"""The held_policy stage: held states from frozen-policy rollouts restore exactly, its ids do not
depend on the worker count, its bad inputs are one-line errors, its starts are its own."""

import dataclasses
import shutil
import subprocess
import sys

import mujoco
import numpy as np
import pyarrow.parquet as pq
import pytest

from pipeline import artifacts
from pipeline.config import build_config
from pipeline.executors import LocalExecutor
from pipeline.upstream import load_configs, load_upstream, stage_params_hash
from stages.held.disturbance import disturbance_test
from stages.held.scene import fresh_scene
from stages.held.skills import SkillError
from stages.held.states import capture_state, restore_state
from stages.held_policy.config import HeldPolicyConfig
from stages.held_policy.reader import LIBRARY_DIR, load_policy_held_states
from stages.held_policy.rollouts import (
    end_reference,
    make_item_env,
    rollout_rng,
)
from stages.held_policy.stage import ATTEMPTS_FILE, HeldPolicyInputError, plan_items
from stages.primitives.build import DEMO, EVAL, NOISE, episode_rng
from stages.primitives.reader import load_base_policy, policy_episode
from tests.stages.held_policy.conftest import REPO, TINY, run


def _upstream(root, names=("decompose", "contacts", "held_states", "primitives")):
    configs = load_configs(TINY, ["decompose", "contacts", "held_states", "primitives"])
    return {n: load_upstream(n, configs[n], root, stage_params_hash(n, configs)) for n in names}


def _cfg(**kw) -> HeldPolicyConfig:
    return build_config(HeldPolicyConfig, {**TINY["held_policy"], **kw}, "held_policy")


@pytest.mark.slow
def test_stored_states_are_the_rollouts_end_states_and_restore_exactly(chain):
    shard = chain / "held_policy" / "shard-00000"
    lib = load_policy_held_states([shard], "GraspBall")
    rows = pq.read_table(shard / ATTEMPTS_FILE).to_pylist()
    assert [r["attempt"] for r in rows] == [0, 1, 2, 3]
    assert lib.size == sum(r["stored"] for r in rows) >= 1, rows
    assert list(lib.config_id) == [r["attempt"] for r in rows if r["stored"]]
    (item, *_) = plan_items(_cfg(chunk_size=4), _upstream(chain))
    policy = load_base_policy(item.primitives_dirs, "GraspBall")
    held_cfg = load_configs(TINY, ["held_states"])["held_states"]
    for k, attempt in enumerate(lib.config_id):
        # the same rollout again, in a new environment: the stored state is its end state
        env = make_item_env(item)
        episode = policy_episode(env, policy, rollout_rng(0, "GraspBall", int(attempt)))
        assert episode.success
        model = env.scene.model
        np.testing.assert_array_equal(capture_state(model, env.data), lib.state[k])
        np.testing.assert_array_equal(end_reference(env, episode.executed), lib.reference[k])
        # the reference is the servo targets the state holds
        fresh = fresh_scene(item.scene_cfg, env.object_xml)
        data = mujoco.MjData(fresh.model)
        restore_state(fresh.model, data, lib.state[k], lib.fingerprint)
        probe = mujoco.MjData(fresh.model)
        fresh.set_action(probe, lib.reference[k])
        np.testing.assert_array_equal(probe.ctrl, data.ctrl)
        # restored in a freshly built model, the next 100 steps are the original's, bit for bit
        for _ in range(100):
            mujoco.mj_step(model, env.data)
            mujoco.mj_step(fresh.model, data)
        np.testing.assert_array_equal(env.data.qpos, data.qpos)
        np.testing.assert_array_equal(env.data.qvel, data.qvel)
        # and its disturbance test gives the stored results exactly
        test = disturbance_test(fresh, data, lib.state[k], held_cfg.disturbance)
        assert test.passed
        np.testing.assert_array_equal(test.translation, lib.translation[k])
        np.testing.assert_array_equal(test.rotation, lib.rotation[k])


@pytest.mark.slow
def test_release_runs_on_the_policy_library(chain):
    (trials,) = sorted((chain / "release").glob("shard-*/trials.parquet"))
    rows = pq.read_table(trials).to_pylist()
    assert len(rows) == 32 and {r["skill"] for r in rows} == {"GraspBall"}  # 2^5 masks x 1
    lib = load_policy_held_states([chain / "held_policy" / "shard-00000"], "GraspBall")
    assert {r["config_id"] for r in rows} <= set(lib.config_id.tolist())
    manifest = artifacts.read_manifest(trials.parent)
    assert {u["stage"] for u in manifest["upstream"]} == {"decompose", "contacts", "held_policy"}


@pytest.mark.slow
def test_artifact_ids_do_not_depend_on_the_worker_count(chain, tmp_path):
    one = artifacts.read_manifest(chain / "held_policy" / "shard-00000")
    data = tmp_path / "data"
    shutil.copytree(chain, data, ignore=shutil.ignore_patterns(".cache", ".locks"))
    with LocalExecutor(2) as ex:
        (rep,) = run("held_policy", data, executor=ex, force=True)
    assert not rep.skipped
    assert rep.manifest["artifact_id"] == one["artifact_id"]
    a = chain / "held_policy" / "shard-00000" / LIBRARY_DIR / "GraspBall.npz"
    b = rep.path / LIBRARY_DIR / "GraspBall.npz"
    assert a.read_bytes() == b.read_bytes()


@pytest.mark.slow
def test_a_missing_primitives_artifact_is_a_one_line_error(chain, tmp_path):
    data = tmp_path / "data"
    shutil.copytree(chain, data, ignore=shutil.ignore_patterns(".cache", ".locks", "primitives"))
    cmd = [sys.executable, "-m", "pipeline.stage", "held_policy", "--data", str(data)]
    for section, body in TINY.items():
        if section != "release":
            cmd += _set_args(section, body)
    out = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=300)
    assert out.returncode != 0
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "primitives" in lines[0] and "missing" in lines[0], out.stderr
    # the held_policy artifact already there is kept as it was
    before = artifacts.read_manifest(chain / "held_policy" / "shard-00000")["artifact_id"]
    assert artifacts.verify_shard(data / "held_policy" / "shard-00000")["artifact_id"] == before


def _set_args(section: str, body, prefix: str = "") -> list[str]:
    out: list[str] = []
    for key, value in body.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out += _set_args(section, value, f"{name}.")
        else:
            text = "[" + ",".join(map(str, value)) + "]" if isinstance(value, list) else value
            out += ["--set", f"{section}.{name}={text}"]
    return out


@pytest.mark.slow
def test_a_skill_without_a_frozen_policy_is_a_one_line_error(chain, tmp_path):
    upstream = _upstream(chain)
    empty = dataclasses.replace(upstream["primitives"], shard_dirs=(tmp_path,))
    with pytest.raises(HeldPolicyInputError) as err:
        plan_items(_cfg(), {**upstream, "primitives": empty})
    msg = str(err.value)
    assert "\n" not in msg and "no frozen policy of skill GraspBall (it has: [])" in msg


def test_an_unknown_skill_is_a_one_line_error():
    with pytest.raises(SkillError) as err:
        HeldPolicyConfig(skills=("Juggle",))
    assert "\n" not in str(err.value) and "unknown Task-A skill 'Juggle'" in str(err.value)
    assert "GraspBall" in str(err.value)  # names the valid ones


def test_the_rollout_starts_are_none_of_the_primitives_demo_or_eval_starts():
    """The starts come from their own stream: the first draws (the object's offset) of 64
    attempts share nothing with primitives' demonstration, noise and evaluation streams."""
    for skill in ("GraspBall", "PourMug"):
        mine = {tuple(rollout_rng(0, skill, k).uniform(-1, 1, 2)) for k in range(64)}
        theirs = {
            tuple(episode_rng(0, skill, s, k).uniform(-1, 1, 2))
            for s in (DEMO, NOISE, EVAL)
            for k in range(256)
        }
        assert len(mine) == 64 and not mine & theirs
    # the stream is a pure function of (seed, skill, attempt)
    a, b = rollout_rng(3, "PickCan", 5), rollout_rng(3, "PickCan", 5)
    assert a.random() == b.random()
    assert rollout_rng(3, "PickCan", 5).random() != rollout_rng(4, "PickCan", 5).random()
