"""The free-range sweep's prefilter (issue 31 #3): a sample it skips must be one at which the
full collision pass finds no contact of the swept finger with the object or the table."""

import mujoco
import numpy as np

from stages.decompose.reader import object_dirs
from stages.held.scene import scene_tools
from stages.held.states import restore_state
from stages.held_states.reader import load_held_states
from stages.release.sweep import _clear_table, _sweep_tools, free_range


def _full_contacts(scene, fmap, data, finger):
    """(any contact of ``finger`` with object/table, any such contact with dist < 0), from the
    full model's collision pass."""
    mujoco.mj_kinematics(scene.model, data)
    mujoco.mj_collision(scene.model, data)
    outside = fmap.object_geom.copy()
    outside[scene.table_geom_id] = True
    touch = pen = False
    for i in range(data.ncon):
        a, b = data.contact.geom[i]
        if (fmap.geom_finger[a] == finger and outside[b]) or (
            fmap.geom_finger[b] == finger and outside[a]
        ):
            touch = True
            pen |= bool(data.contact.dist[i] < 0)
    return touch, pen


def test_prefilter_never_skips_a_sample_the_full_check_finds_in_contact(held_upstream):
    upstream, _ = held_upstream
    objects = object_dirs(upstream["decompose"].shard_dirs)
    rng = np.random.default_rng(7)
    counts = {"skipped": 0, "checked": 0, "blocked": 0}
    for skill in ("GraspBall", "PourMug"):
        lib = load_held_states(upstream["held_states"].shard_dirs, skill)
        xml = str(objects[lib.object_id] / "object.xml")
        scene, fmap, fp = scene_tools(upstream["contacts"].config.scene, xml)
        tools = _sweep_tools(scene, fmap)
        joints = sorted(tools.owner)
        adr = scene.finger_qpos_adr
        lo = np.array([tools.samples[j][0] for j in joints])
        hi = np.array([tools.samples[j][-1] for j in joints])
        data = mujoco.MjData(scene.model)
        probe = mujoco.MjData(scene.model)
        for trial in range(12):
            restore_state(scene.model, data, lib.state[trial % lib.size], fp)
            # poses near contact: the held grasp, its fingers moved a little (or a lot) at random
            spread = (0.05, 0.2, 0.6)[trial % 3]
            q = data.qpos[adr[joints]] + spread * (hi - lo) * rng.uniform(-1, 1, len(joints))
            data.qpos[adr[joints]] = np.clip(q, lo, hi)
            kin = mujoco.MjData(scene.model)
            kin.qpos[:] = data.qpos
            mujoco.mj_kinematics(scene.model, kin)
            clear = _clear_table(tools, kin, joints)
            for i, j in enumerate(joints):
                for s, value in enumerate(tools.samples[j]):
                    probe.qpos[:] = data.qpos
                    probe.qpos[adr[j]] = value
                    touch, pen = _full_contacts(scene, fmap, probe, tools.owner[j])
                    counts["blocked"] += pen
                    if clear[i, s]:
                        counts["skipped"] += 1
                        assert not touch, (
                            skill,
                            trial,
                            j,
                            s,
                        )  # no contact at all, not only none < 0
                    else:
                        counts["checked"] += 1
            # and the sweep's answer is the full one's
            subset = rng.choice(joints, size=rng.integers(1, len(joints) + 1), replace=False)
            subset = np.sort(subset)
            assert free_range(scene, fmap, data, subset) == free_range(
                scene, fmap, data, subset, prefilter=False
            )
    # the poses exercised all three: skipped samples, checked ones, and real penetrations
    assert counts["skipped"] > 0 and counts["checked"] > 0 and counts["blocked"] > 0, counts
