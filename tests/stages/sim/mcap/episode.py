"""A tiny MuJoCo episode written through EpisodeWriter, and readers for it (not a test module).

Shared by test_writer.py (what a written episode contains) and test_writer_robustness.py
(errors, options, processes).
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from stages.sim.mcap.contacts import contacts_from_data
from stages.sim.mcap.writer import EpisodeWriter
from tests.stages.sim.mcap.checks import read_messages

__all__ = [
    "FINGERS",
    "FRAMES",
    "GOAL",
    "LAYOUT",
    "SUBSTEPS",
    "XML",
    "apply",
    "make_model",
    "quat_xyzw_to_wxyz",
    "read_messages",
    "simulate_episode",
    "static_scene",
    "vec",
]

# A hull mesh whose vertices span [0, 0.04]^3 in the object frame (MuJoCo re-centres it).
HULL = " ".join(f"{x} {y} {z}" for x in (0, 0.04) for y in (0, 0.04) for z in (0, 0.04))
XML = f"""
<mujoco model="tiny">
  <option timestep="0.002"/>
  <asset>
    <mesh name="hull" vertex="{HULL}"/>
    <mesh name="tet" vertex="0 0 0  .03 0 0  0 .03 0  0 0 .03"/>
  </asset>
  <worldbody>
    <geom name="floor" type="plane" size="0 0 .05" rgba=".9 .9 .9 1"/>
    <geom name="table" type="box" pos="0 0 .05" size=".3 .3 .05" rgba=".6 .4 .2 1"/>
    <body name="base" pos="0 0 .4">
      <geom type="cylinder" size=".02 .02"/>
      <body name="link1">
        <joint name="j1" type="hinge" axis="0 1 0" range="-1.5 1.5"/>
        <geom type="capsule" fromto="0 0 0 .12 0 0" size=".012"/>
        <body name="tip" pos=".12 0 0">
          <joint name="j2" type="hinge" axis="0 1 0" range="-1.5 1.5"/>
          <geom type="sphere" size=".015"/>
          <geom type="ellipsoid" size=".01 .015 .02" pos=".02 0 0" euler=".3 .2 .1"/>
          <geom type="mesh" mesh="tet" contype="0" conaffinity="0" group="2" rgba="0 0 1 1"/>
        </body>
      </body>
    </body>
    <body name="object" pos=".05 0 .12">
      <freejoint/>
      <geom name="hull_000" type="mesh" mesh="hull" group="3"/>
    </body>
    <body pos="-.1 0 .13">
      <freejoint/>
      <geom type="sphere" size=".02"/>
    </body>
  </worldbody>
  <actuator>
    <position joint="j1" kp="5"/>
    <position joint="j2" kp="2"/>
  </actuator>
</mujoco>
"""
FRAMES, SUBSTEPS = 60, 5
FINGERS = ("ff", "mf", "rf", "lf", "th")  # the hand spec's finger names, used by the layout
LAYOUT = Path(__file__).parents[4] / "assets" / "foxglove" / "dexforge_layout.json"
GOAL = ([0.2, 0.1, 0.12], [np.cos(0.3), 0.0, 0.0, np.sin(0.3)])


def make_model() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(XML)


def quat_xyzw_to_wxyz(q: dict) -> np.ndarray:
    return np.array([q.get("w", 0.0), q.get("x", 0.0), q.get("y", 0.0), q.get("z", 0.0)])


def vec(v: dict) -> np.ndarray:
    return np.array([v.get("x", 0.0), v.get("y", 0.0), v.get("z", 0.0)])


def apply(pos: np.ndarray, quat: np.ndarray, point: np.ndarray) -> np.ndarray:
    out = np.zeros(3)
    mujoco.mju_rotVecQuat(out, point, quat)
    return pos + out


def simulate_episode(path: Path, seed: int = 0, **writer_kwargs) -> dict:
    """Simulates FRAMES frames and writes them; returns what was simulated."""
    model = make_model()
    data = mujoco.MjData(model)
    rng = np.random.default_rng(seed)
    obj = model.body("object").id
    record = {"t": [], "xpos": [], "xquat": [], "contacts": [], "geom_xpos": None, "field": []}
    metadata = {"artifact_id": f"test-{seed}", "object": "hull_cube", "seed": str(seed)}
    with EpisodeWriter(path, model, metadata=metadata, goal_body=obj, **writer_kwargs) as w:
        for k in range(FRAMES):
            data.ctrl[:] = 0.6 * np.sin(0.05 * k + np.array([0.0, 1.0])) + 0.01 * rng.normal(size=2)
            for _ in range(SUBSTEPS):
                mujoco.mj_step(model, data)
            contacts = contacts_from_data(model, data, body_filter=[obj])
            force = dict.fromkeys(FINGERS, 0.0) | {"ff": float(contacts.magnitudes.sum())}
            field = {f: rng.random(33) if f == "ff" else np.zeros(33) for f in FINGERS}
            w.write_frame(
                data.time,
                data,
                contacts=contacts,
                numeric={
                    "/fingers/force": force,
                    "/fingers/contact": {f: float(v > 0) for f, v in force.items()},
                    # The channel shapes of stages/sim/mcap/episode.py, which the layout plots.
                    "/tactile/summary": {
                        f"{f}_depth_max": float(v.max()) for f, v in field.items()
                    },
                    "/tactile/field": field,
                    "/joints": {"q": data.qpos[7:9].copy(), "target": data.ctrl.copy()},
                    "/object/goal_error": {
                        "distance": float(np.linalg.norm(data.xpos[obj] - GOAL[0])),
                        "dyaw": 0.1,
                    },
                },
                frames={"goal": GOAL} if k == 0 else None,
            )
            if record["geom_xpos"] is None:
                record["geom_xpos"] = data.geom_xpos.copy()
                record["geom_xmat"] = data.geom_xmat.copy()
            record["t"].append(data.time)
            record["xpos"].append(data.xpos.copy())
            record["xquat"].append(data.xquat.copy())
            record["contacts"].append(contacts)
            record["field"].append(field["ff"])
        w.update_metadata({"outcome": "success", "reason": "settled"})
    record["model"] = model
    return record


def static_scene(path: Path) -> tuple[dict, dict]:
    messages = read_messages(path)
    first_tf = next(m for topic, _, m in messages if topic == "/tf")
    poses = {"world": (np.zeros(3), np.array([1.0, 0, 0, 0]))}
    for tf in first_tf["transforms"]:
        poses[tf["child_frame_id"]] = (vec(tf["translation"]), quat_xyzw_to_wxyz(tf["rotation"]))
    entities = {}
    for topic, _, m in messages:
        if topic.startswith("/scene/"):
            entities.update({e["id"]: e for e in m.get("entities", [])})
    return entities, poses
