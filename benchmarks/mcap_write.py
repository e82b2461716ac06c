"""Benchmark: writing an episode to MCAP vs. simulating it, and bytes per frame.

Simulates N frames of a hand-on-table scene (``substeps`` x ``mj_step`` per frame) and, in the
same loop, writes each frame with :class:`stages.sim.mcap.writer.EpisodeWriter` (``/tf``,
``/contacts`` from ``contacts_from_data`` and the per-finger force / contact / tactile / joint /
pose-error JSON channels a stage writes). Simulation and writing are timed separately per frame
with ``time.process_time`` (CPU time of this process, so other load on a shared machine does not
inflate one phase more than the other), and the ratio compares the two in the same run.

The default scene is a procedural 5-finger hand (27 bodies, 26 position-controlled joints) that
presses a convex object on a table. ``--model`` benchmarks any MJCF instead, placed above a table
with a box under it and driven by slow sweeps around the middle of its control ranges; e.g.
``--model assets/hands/dexforge_right/dexforge_right.xml``.

Usage:
    python -m benchmarks.mcap_write [--frames 500] [--substeps 10] [--model PATH]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np
from mcap.reader import make_reader

from stages.sim.mcap.contacts import contacts_from_data
from stages.sim.mcap.writer import EpisodeWriter

FINGERS = ("th", "ff", "mf", "rf", "lf")  # procedural hand
MARKERS = 33  # tactile markers per fingertip


def procedural_hand_xml() -> str:
    """A 5-finger hand on a 6-DoF wrist above a table with a convex object under the palm."""
    rng = np.random.default_rng(0)
    cloud = rng.normal(size=(64, 3))
    cloud = 0.03 * cloud / np.linalg.norm(cloud, axis=1, keepdims=True) * [1.0, 0.8, 0.6]
    fingers, actuators = [], []
    for i, name in enumerate(FINGERS):
        y = -0.04 + 0.02 * i
        x0 = 0.02 if name == "th" else 0.05
        links = ""
        for k, length in enumerate((0.045, 0.03, 0.025)):
            axis = "0 0 1" if k == 0 else "0 1 0"
            links += (
                f'<body name="{name}{k}" pos="{0.0 if k == 0 else 0.035} 0 0">'
                f'<joint name="{name}_j{k}" axis="{axis}" range="-0.3 1.5"/>'
                f'<geom type="capsule" fromto="0 0 0 {length} 0 0" size=".009"/>'
            )
            actuators.append(f'<position joint="{name}_j{k}" kp="2" ctrlrange="-0.3 1.5"/>')
        tip = (
            f'<body name="{name}_tip" pos=".03 0 0"><joint name="{name}_j3" axis="0 1 0" '
            f'range="0 1.5"/><geom type="sphere" size=".01"/>'
            f'<geom type="box" size=".008 .007 .002" pos=".004 0 -.008" rgba=".9 .5 .2 1"/></body>'
        )
        actuators.append(f'<position joint="{name}_j3" kp="1" ctrlrange="0 1.5"/>')
        fingers.append(
            f'<body pos="{x0} {y} 0" euler="0 0.3 0">{links}{tip}' + "</body>" * 3 + "</body>"
        )
    wrist_joints = "".join(
        f'<joint name="w{a}" type="{t}" axis="{ax}"/>'
        for a, t, ax in (
            ("x", "slide", "1 0 0"),
            ("y", "slide", "0 1 0"),
            ("z", "slide", "0 0 1"),
            ("rx", "hinge", "1 0 0"),
            ("ry", "hinge", "0 1 0"),
            ("rz", "hinge", "0 0 1"),
        )
    )
    wrist_act = "".join(
        f'<position joint="w{a}" kp="{kp}" ctrlrange="-0.2 0.2"/>'
        for a, kp in (("x", 300), ("y", 300), ("z", 300), ("rx", 20), ("ry", 20), ("rz", 20))
    )
    verts = " ".join(f"{v:.5f}" for v in cloud.ravel())
    return f"""
<mujoco model="bench_hand">
  <option timestep="0.002" integrator="implicitfast" cone="pyramidal"/>
  <default><joint type="hinge" damping="0.05" armature="0.001"/>
    <geom friction="1 0.005 0.0001" rgba=".3 .3 .35 1"/></default>
  <asset><mesh name="hull_000" vertex="{verts}"/></asset>
  <worldbody>
    <light pos="0 0 1"/>
    <geom name="table" type="box" pos="0 0 -0.02" size=".4 .4 .02" rgba=".6 .45 .3 1"/>
    <body name="object" pos="0.07 0 0.02"><freejoint/>
      <geom name="hull_000" type="mesh" mesh="hull_000" density="400"/></body>
    <body name="wrist" pos="0 0 0.11" gravcomp="1">{wrist_joints}
      <geom name="palm" type="box" pos=".03 0 0" size=".045 .05 .01"/>
      {"".join(fingers)}
    </body>
  </worldbody>
  <actuator>{wrist_act}{"".join(actuators)}</actuator>
</mujoco>"""


def model_on_table(path: Path) -> mujoco.MjModel:
    """An MJCF (e.g. a hand) with a table just below its geoms and a box under its centre."""
    spec = mujoco.MjSpec.from_file(str(path))
    probe = spec.copy().compile()
    data = mujoco.MjData(probe)
    mujoco.mj_forward(probe, data)
    low = float((data.geom_xpos[:, 2] - probe.geom_rbound).min())
    centre = data.xpos[1:].mean(axis=0)
    top = low - 0.01
    box = spec.worldbody.add_body(name="object", pos=[centre[0], centre[1], top + 0.03])
    box.add_freejoint()
    box.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.03, 0.04, 0.03], density=300)
    spec.worldbody.add_geom(
        name="table",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.5, 0.5, 0.02],
        pos=[centre[0], centre[1], top - 0.02],
    )
    return spec.compile()


def controls(model: mujoco.MjModel, t: float, procedural: bool, rng) -> np.ndarray:
    """Actuator targets at time ``t`` [s]: press down and curl; for ``--model``, slow sweeps
    over the middle of each control range."""
    lo, hi = model.actuator_ctrlrange[:, 0], model.actuator_ctrlrange[:, 1]
    if not procedural:
        mid = np.clip(0.0, lo, hi)
        return np.clip(mid + 0.15 * (hi - lo) * np.sin(2 * t + np.arange(model.nu)), lo, hi)
    ctrl = np.zeros(model.nu)
    ctrl[0] = 0.03 * np.sin(2 * t)  # slide x: push the object back and forth
    ctrl[2] = -0.06 * min(t / 0.5, 1.0)  # slide z: lower the palm onto the object
    curl = 0.6 * (0.5 - 0.5 * np.cos(3 * t))
    ctrl[6:] = np.clip(curl + 0.05 * rng.normal(size=model.nu - 6), lo[6:], hi[6:])
    return ctrl


def fingertips(model: mujoco.MjModel, obj: int) -> list[int]:
    """Up to five leaf bodies (no children) other than the object: the fingertips."""
    parents = set(model.body_parentid[1:].tolist())
    return [b for b in range(1, model.nbody) if b not in parents and b != obj][:5]


def finger_payload(model, data, tips: list[int], obj: int) -> dict[str, dict]:
    """The per-frame numeric channels a stage writes (computed outside the timed write).

    The force proxy is penetration depth; the 33-marker field is a dense Gaussian bump per
    contact (every marker non-zero in contact: the costly case for JSON).
    """
    body_of = model.geom_bodyid
    names = [model.body(b).name or f"body_{b}" for b in tips]
    force = dict.fromkeys(names, 0.0)
    field = {f: np.zeros(MARKERS) for f in names}
    markers = np.arange(MARKERS)
    for i in range(data.ncon):
        b1, b2 = body_of[data.contact.geom1[i]], body_of[data.contact.geom2[i]]
        for f, tip in zip(names, tips, strict=True):
            if tip in (b1, b2):
                depth = max(-data.contact.dist[i], 0.0)
                force[f] += 1e3 * depth
                field[f] += 1e3 * depth * np.exp(-0.5 * ((markers - (i * 7) % MARKERS) / 3.0) ** 2)
    goal = np.array([0.1, 0.0, 0.02])
    err = data.xpos[obj] - goal if obj >= 0 else np.zeros(3)
    q, target = data.qpos[-model.nu :], data.ctrl
    # The channel shapes of stages/sim/mcap/episode.py (the synthesize stage's export).
    return {
        "/fingers/force": force,
        "/fingers/contact": {f: float(v > 0) for f, v in force.items()},
        "/tactile/summary": {
            **{f"{f}_depth_max": float(v.max()) for f, v in field.items()},
            **{f"{f}_shear_mean": float(v.mean()) for f, v in field.items()},
            **{f"{f}_markers": float((v > 0).sum()) for f, v in field.items()},
        },
        "/tactile/field": field,
        "/joints/position": {f"j{i}": float(v) for i, v in enumerate(q)},
        "/joints/target": {f"j{i}": float(v) for i, v in enumerate(target)},
        "/object/goal_error": {
            "dx": float(err[0]),
            "dy": float(err[1]),
            "dyaw": 0.0,
            "distance": float(np.linalg.norm(err[:2])),
        },
    }


def run(model: mujoco.MjModel, frames: int, substeps: int, path: Path, procedural: bool) -> dict:
    """Simulates and writes one episode; returns seconds per phase."""
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    obj = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "object")
    tips = fingertips(model, obj)
    body_filter = [obj] if obj >= 0 else None
    times = {"simulate": 0.0, "contacts": 0.0, "write": 0.0, "close": 0.0, "open": 0.0}
    ncon = 0
    tic = time.process_time()
    writer = EpisodeWriter(path, model, metadata={"object": "bench", "seed": "0"}, overwrite=True)
    times["open"] = time.process_time() - tic
    for _ in range(frames):
        data.ctrl[:] = controls(model, data.time, procedural, rng)
        tic = time.process_time()
        for _ in range(substeps):
            mujoco.mj_step(model, data)
        times["simulate"] += time.process_time() - tic
        numeric = finger_payload(model, data, tips, obj)
        tic = time.process_time()
        contacts = contacts_from_data(model, data, body_filter)
        times["contacts"] += time.process_time() - tic
        tic = time.process_time()
        writer.write_frame(data.time, data, contacts=contacts, numeric=numeric)
        times["write"] += time.process_time() - tic
        ncon += data.ncon
    tic = time.process_time()
    writer.close()
    times["close"] = time.process_time() - tic
    times["ncon"] = ncon / frames
    return times


def raw_bytes_per_topic(path: Path) -> dict[str, int]:
    """Uncompressed message bytes per topic."""
    sizes: dict[str, int] = {}
    with path.open("rb") as stream:
        for _, channel, message in make_reader(stream).iter_messages():
            sizes[channel.topic] = sizes.get(channel.topic, 0) + len(message.data)
    return sizes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=int, default=500, help="frames per episode")
    parser.add_argument("--substeps", type=int, default=10, help="mj_step calls per frame")
    parser.add_argument("--model", type=Path, default=None, help="MJCF to use instead")
    args = parser.parse_args()
    if args.frames < 2 or args.substeps < 1:
        parser.error("--frames must be >= 2 and --substeps >= 1")
    procedural = args.model is None
    if procedural:
        model = mujoco.MjModel.from_xml_string(procedural_hand_xml())
    else:
        model = model_on_table(args.model)
    with tempfile.TemporaryDirectory() as tmp:
        run(model, 20, args.substeps, Path(tmp) / "warmup.mcap", procedural)
        t = run(model, args.frames, args.substeps, Path(tmp) / "episode.mcap", procedural)
        size = (Path(tmp) / "episode.mcap").stat().st_size
        run(model, 1, args.substeps, Path(tmp) / "one.mcap", procedural)
        static = (Path(tmp) / "one.mcap").stat().st_size
        with (Path(tmp) / "episode.mcap").open("rb") as stream:
            summary = make_reader(stream).get_summary()
        raw = raw_bytes_per_topic(Path(tmp) / "episode.mcap")
    write = t["open"] + t["contacts"] + t["write"] + t["close"]
    n = args.frames
    name = "procedural hand" if procedural else args.model.name
    print(
        f"model: {name} (nbody={model.nbody}, nu={model.nu}, timestep={model.opt.timestep} s), "
        f"{n} frames x {args.substeps} substeps, {t['ncon']:.1f} contacts/frame, "
        f"{len(summary.channels)} channels, {summary.statistics.message_count} messages"
    )
    rows = [
        ("simulate (mj_step x substeps)", t["simulate"]),
        ("open writer + static scene", t["open"]),
        ("contacts_from_data", t["contacts"]),
        ("write_frame (tf, contacts, json)", t["write"]),
        ("close (summary, index)", t["close"]),
        ("write total", write),
    ]
    print(f"{'phase':<34}{'total [ms]':>12}{'per frame [us]':>16}")
    for label, seconds in rows:
        print(f"{label:<34}{seconds * 1e3:>12.1f}{seconds / n * 1e6:>16.1f}")
    print(
        "uncompressed message bytes per frame: "
        + ", ".join(
            f"{topic} {count / n:.0f}"
            for topic, count in sorted(raw.items(), key=lambda kv: -kv[1])
        )
    )
    per_frame = (size - static) / (n - 1)
    print(f"file: {size} bytes, {size / n:.0f} bytes/frame overall, {per_frame:.0f} bytes/frame")
    print(f"      excluding the {static}-byte single-frame file (header, static scene, summary)")
    print(f"ratio write / simulate = {write / t['simulate']:.2f} (target < 1)")


if __name__ == "__main__":
    main()
