"""Diagnosis of synthesize's pushes for one hand: per push attempt, why it ended and the numbers
that say why (issue 26: the Menagerie hand's pushes failed where dexforge's succeeded).

Replays every attempt of the first configurations exactly as synthesize draws them (the same
seeds, directions and checks, :class:`stages.synthesize.push.PushSimulator`) and prints per
attempt: the outcome; the contacting pads' heights on the object at the push start (object
frame) [mm]; the largest wrist tracking error (translation, actuated wrist vs its target) [mm];
the largest drift of hand joints outside the action (a hand's own wrist, e.g. Menagerie's
WRJ1/WRJ2) [deg]; the hand bodies that touched the table or floor; the largest object tilt
[deg]; and the mounted mass [kg]. A summary line gives the outcome counts and the medians.

Run from the repository root on the data folder of ``python -m benchmarks.hands --data DIR``
(the same fast settings):
    python -m benchmarks.push_diagnosis --data DIR/menagerie_shadow_right \\
        --hand menagerie_shadow_right [--configs 12]
"""

from __future__ import annotations

import argparse
import collections
import os
import sys
from pathlib import Path

import mujoco
import mujoco.rollout
import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from benchmarks.hands import sections  # noqa: E402
from pipeline.registry import UpstreamView, item_rng  # noqa: E402
from pipeline.schema import build_config  # noqa: E402
from stages.contacts.config import ContactsConfig  # noqa: E402
from stages.decompose.reader import object_dirs  # noqa: E402
from stages.relocation.contact import quat_to_mat  # noqa: E402
from stages.sim.scene_config import scene_from_config  # noqa: E402
from stages.synthesize.config import SynthesizeConfig  # noqa: E402
from stages.synthesize.push import PushSimulator, push_direction  # noqa: E402
from stages.synthesize.reader import push_configs  # noqa: E402
from tests.settings import fast  # noqa: E402

_STATE = mujoco.mjtState.mjSTATE_FULLPHYSICS


def attempt_numbers(sim: PushSimulator, contact, direction) -> dict:
    """The numbers of one push attempt, replayed over the steps the simulator ran."""
    scene, m = sim.scene, sim.model
    result = sim.simulate(contact, direction, 0.0)
    ctrl = sim.controls(sim._start(contact), direction, 0.0, contact)[: result.steps]
    state = np.empty(mujoco.mj_stateSize(m, _STATE))
    mujoco.mj_getState(m, sim.data, state, _STATE)
    states = mujoco.rollout.rollout(m, sim.data, state[None], ctrl[None])[0][0]
    action_adr = set(scene.wrist_qpos_adr) | set(scene.finger_qpos_adr)
    own = [
        int(m.jnt_qposadr[j])
        for j in range(m.njnt)
        if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE
        and m.jnt_qposadr[j] not in action_adr
        and m.jnt_bodyid[j] != scene.object_body_id
    ]
    d = mujoco.MjData(m)
    wrist_err, tilt, drift, table = 0.0, 0.0, 0.0, set()
    q_own0 = None
    for k in range(0, len(states), 5):
        mujoco.mj_setState(m, d, states[k], _STATE)
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        target = ctrl[k, scene.actuator_ids[:3]]
        wrist_err = max(wrist_err, float(np.abs(d.qpos[scene.wrist_qpos_adr[:3]] - target).max()))
        obj = d.qpos[scene.object_qpos_adr : scene.object_qpos_adr + 7]
        tilt = max(tilt, float(np.degrees(np.arccos(np.clip(quat_to_mat(obj[3:])[2, 2], -1, 1)))))
        if own:
            q_own0 = d.qpos[own].copy() if q_own0 is None else q_own0
            drift = max(drift, float(np.degrees(np.abs(d.qpos[own] - q_own0).max())))
        for c in d.contact[: d.ncon]:
            b1, b2 = m.geom_bodyid[c.geom1], m.geom_bodyid[c.geom2]
            for a, b in ((b1, b2), (b2, b1)):
                if a == 0 and b not in (0, scene.object_body_id) and c.dist < 0:
                    table.add(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, int(b)))
    rot = quat_to_mat(contact.object_pose[3:])
    mujoco.mj_setState(m, d, states[0], _STATE)
    mujoco.mj_kinematics(m, d)
    pads = (d.site_xpos[scene.pad_site_ids] - contact.object_pose[:3]) @ rot
    return {
        "reason": result.reason,
        "pad_z_mm": np.round(pads[np.asarray(contact.in_contact, bool), 2] * 1e3).tolist(),
        "wrist_err_mm": round(wrist_err * 1e3, 1),
        "own_joint_drift_deg": round(drift, 1),
        "table_touch": sorted(table),
        "tilt_deg": round(tilt, 1),
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", type=Path, required=True, help="one hand's data folder")
    p.add_argument("--hand", required=True)
    p.add_argument("--configs", type=int, default=12)
    p.add_argument("--samples", type=int, default=32, help="as given to benchmarks.hands")
    args = p.parse_args(argv)
    if "DEXFORGE_SHARED" not in os.environ and (REPO.parent / "shared").is_dir():
        os.environ["DEXFORGE_SHARED"] = str(REPO.parent / "shared")
    ns = argparse.Namespace(
        objects=[], samples=args.samples, configs=args.configs, skills=[], attempts=1
    )
    raw = fast(sections(args.hand, ns))
    ccfg = build_config(ContactsConfig, raw["contacts"], "contacts")
    scfg = build_config(SynthesizeConfig, raw["synthesize"], "synthesize")
    shards = tuple(sorted((args.data / "contacts").glob("shard-*")))
    configs = push_configs({"contacts": UpstreamView("contacts", shards, (), ccfg)}, scfg)
    objects = object_dirs(sorted((args.data / "decompose").glob("shard-*")))
    scene = scene_from_config(ccfg, objects[configs[0].object_id] / "object.xml")
    sim = PushSimulator(scene, scfg)
    root = scene.model.body(scene.hand.root_body).id if not scene.hand.has_wrist else 0
    print(f"{args.hand}: mounted mass {scene.model.body_subtreemass[root]:.2f} kg")
    rows = []
    for index, contact in enumerate(configs):
        rng = item_rng(scfg.seed, index)
        for attempt in range(scfg.attempts):
            row = attempt_numbers(sim, contact, push_direction(contact, scfg.direction_spread, rng))
            rows.append(row)
            print(f"config {index} attempt {attempt}: {row}")
            if row["reason"] == "accepted":
                break
    counts = collections.Counter(r["reason"] for r in rows)
    med = {k: float(np.median([r[k] for r in rows])) for k in ("wrist_err_mm", "tilt_deg")}
    drift = float(np.median([r["own_joint_drift_deg"] for r in rows]))
    print(
        f"outcomes {dict(counts)}; median wrist error {med['wrist_err_mm']:.1f} mm, own-joint "
        f"drift {drift:.1f} deg, tilt {med['tilt_deg']:.1f} deg; attempts touching the table "
        f"{sum(bool(r['table_touch']) for r in rows)}/{len(rows)}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
