"""The release trial's fast paths (steps in C, the early-stopped push check, the filtered
free-range sweep) against the plain step-by-step loop (issue 31 #3: results must not move)."""

import dataclasses

import mujoco
import numpy as np

from stages.decompose.reader import object_dirs
from stages.held.scene import scene_tools
from stages.held_states.reader import load_held_states
from stages.release.config import TrialParams
from stages.release.masks import parse_mask
from stages.release.trials import HeldStart, TrialScene, run_trial


def _both(scene, fmap, fp, lib, k, mask, params, seed):
    """(fast outcome, its end qpos, step-by-step outcome, its end qpos, steps seen)."""
    out = []
    for on_step in (None, _Count()):
        data = mujoco.MjData(scene.model)
        rng = np.random.default_rng(seed)
        start = HeldStart(lib.state[k], lib.reference[k], fp)
        o = run_trial(TrialScene(scene, fmap), data, start, mask, params, rng, on_step)
        out += [o, data.qpos.copy()]
    return (*out, on_step.n)


class _Count:
    """An on_step callback that only counts (it forces the step-by-step loop)."""

    def __init__(self):
        self.n = 0

    def __call__(self, data):
        self.n += 1


def test_fast_trial_equals_the_step_by_step_loop_bit_for_bit(held_upstream):
    upstream, _ = held_upstream
    objects = object_dirs(upstream["decompose"].shard_dirs)
    lib = load_held_states(upstream["held_states"].shard_dirs, "GraspBall")
    xml = str(objects[lib.object_id] / "object.xml")
    scene, fmap, fp = scene_tools(upstream["contacts"].config.scene, xml)
    params = TrialParams(horizon_seconds=0.2, settle_seconds=0.1)
    cases = [("00000", params), ("11111", params), ("00111", params), ("11100", params)]
    cases.append(("00111", dataclasses.replace(params, clean_force=0.0)))  # never clean
    cases.append(("00011", dataclasses.replace(params, clean_force=50.0)))  # check stays open
    # the late window over the whole horizon, no settle; a one-step window, pushes every step
    cases.append(("01011", dataclasses.replace(params, clean_window=1.0, settle_seconds=0.0)))
    every_step = dataclasses.replace(params, clean_window=0.0, disturbance_interval=0.002)
    cases.append(("10100", every_step))
    cases.append(("00110", dataclasses.replace(every_step, clean_force=50.0)))
    seen = set()
    for i, (name, p) in enumerate(cases):
        fast, q_fast, slow, q_slow, n = _both(
            scene, fmap, fp, lib, i % lib.size, parse_mask(name), p, seed=i
        )
        # the slow path stepped every step (2 ms each)
        assert n == round((p.horizon_seconds + p.settle_seconds) / 0.002)
        assert np.array_equal(q_fast, q_slow), name
        for a, b in zip(fast, slow, strict=True):
            assert np.array_equal(a, b, equal_nan=True), (name, fast, slow)
        seen.add(fast.clean)
        if p.clean_force == 0.0:
            assert not fast.clean
    assert seen == {True, False}  # both answers of the early-stopped check were exercised


def test_push_check_matches_finger_forces_on_every_released_set(held_upstream):
    """The check's verdict (with its shortcut for steps whose contacts name no released geom)
    equals thresholding finger_forces, for each single finger and pairs, in held states."""
    from stages.held.fingers import finger_forces
    from stages.held.states import restore_state
    from stages.release.stepping import PushCheck

    upstream, _ = held_upstream
    objects = object_dirs(upstream["decompose"].shard_dirs)
    lib = load_held_states(upstream["held_states"].shard_dirs, "GraspBall")
    xml = str(objects[lib.object_id] / "object.xml")
    scene, fmap, fp = scene_tools(upstream["contacts"].config.scene, xml)
    data = mujoco.MjData(scene.model)
    verdicts = set()
    for k in range(lib.size):
        restore_state(scene.model, data, lib.state[k], fp)
        mujoco.mj_step(scene.model, data)
        forces = finger_forces(scene, data, fmap)
        for f in range(fmap.n_fingers):
            for g in (f, (f + 1) % fmap.n_fingers):
                released = np.zeros(fmap.n_fingers, dtype=bool)
                released[[f, g]] = True
                for threshold in (1e-3, 0.2, 5.0):
                    check = PushCheck(scene, fmap, released, threshold)
                    check(data)
                    expect = bool(np.any(forces[released] >= threshold))
                    assert check.pushed == expect and check.open == (not expect)
                    verdicts.add(expect)
    assert verdicts == {True, False}


def test_finger_forces_sums_the_normal_force_of_each_fingers_object_contacts(held_upstream):
    """finger_forces equals an independent contact-by-contact sum of
    mj_contactForce's normal component over the finger-object contacts, bit for bit, in held
    states and as the hand opens over the table (contacts it must leave out: object-table,
    hand-table); with the object on either side of a contact (a map where a finger's geoms are
    the "object"), and with contacts in a geom gap (no constraint row: ``efc_address`` -1)."""
    import copy
    import types

    from stages.held.fingers import finger_forces
    from stages.held.states import restore_state

    upstream, _ = held_upstream
    objects = object_dirs(upstream["decompose"].shard_dirs)
    lib = load_held_states(upstream["held_states"].shard_dirs, "GraspBall")
    xml = str(objects[lib.object_id] / "object.xml")
    scene, fmap, fp = scene_tools(upstream["contacts"].config.scene, xml)
    # the swapped map: finger 0's geoms are the "object", the object's geoms are finger 0's
    swapped = types.SimpleNamespace(
        object_geom=fmap.geom_finger == 0,
        geom_finger=np.where(fmap.object_geom, 0, -1),
        n_fingers=fmap.n_fingers,
    )
    gapped = copy.copy(scene.model)  # contacts closer than 1 cm are found, only touching ones act
    gapped.geom_margin[:] = 0.01
    gapped.geom_gap[:] = 0.01
    seen = {"kept": 0, "other": 0, "object first": 0, "gap": 0}

    def check(m, data) -> None:
        for fm in (fmap, swapped):
            want, wrench = np.zeros(fm.n_fingers), np.zeros(6)
            for i in range(data.ncon):
                c = data.contact[i]
                first = bool(fm.object_geom[c.geom1])
                other = c.geom2 if first else c.geom1 if fm.object_geom[c.geom2] else None
                finger = -1 if other is None else fm.geom_finger[other]
                if finger < 0:
                    seen["other"] += 1
                elif c.efc_address < 0:
                    seen["gap"] += 1
                else:
                    seen["kept"] += 1
                    seen["object first"] += first
                    mujoco.mj_contactForce(m, data, i, wrench)
                    want[finger] += wrench[0]
            got = finger_forces(types.SimpleNamespace(model=m), data, fm)
            assert np.array_equal(got, want)

    for m in (scene.model, gapped):
        data = mujoco.MjData(m)
        for k in range(min(lib.size, 4)):
            restore_state(scene.model, data, lib.state[k], fp)
            for _ in range(3):
                mujoco.mj_step(m, data)
                check(m, data)
            # open the hand and lower the wrist: the object falls onto the table
            a = np.array(lib.reference[k], dtype=float)
            a[6:] = scene.hand.pose_vector("open")
            a[2] -= 0.15
            data.ctrl[scene.actuator_ids] = scene.action_ctrl(a[None])[0]
            for _ in range(20):
                mujoco.mj_step(m, data, nstep=25)
                check(m, data)
    assert all(seen.values()), seen
