"""Raw mj_step rate of the tabletop scene: the physical limit every later stage is compared to.

For the shipped hand with each procedural object on the table, under random position targets
(new targets every 50 ms, wrist sweeping over the object), it measures:

* steps/s on one core (``mj_step`` loop);
* steps/s with the tactile field computed after every step, the field's own time per call
  [us] (timed around each call) and its cost as a fraction of a bare step (over the same
  trajectory), for each backend of :class:`stages.sim.tactile.TactilePads` (numba, numpy),
  and the share of steps in which a fingertip marker touches something;
* steps/s with MuJoCo's multithreaded ``rollout`` on all cores;

and, as the baseline measured in the same run, the same hand with mesh fingertips (each distal
capsule replaced by a convex mesh of the same shape), the collision geometry of the reference
Shadow model (about 18,000 steps/s on one core, MuJoCo 4.0.1). Objects are the procedural
catalog's shapes, each as one convex hull (run decompose for the CoACD hulls and pass
``--objects data/decompose/.../objects``).

Usage (from the repository root):
    python -m benchmarks.step_rate [--steps 4000] [--objects DIR] [--hand dexforge_right]
        [--object NAME]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import numpy as np
import trimesh
import yaml
from mujoco import rollout

from stages.sim.hand_spec import HAND_ROOT, load_hand_spec
from stages.sim.scene import build_scene
from stages.sim.tactile import BACKENDS, TactilePads

ROOT = Path(__file__).resolve().parents[1]


def procedural_objects(out: Path) -> list[Path]:
    """Write one single-hull object.xml per procedural catalog entry."""
    from stages.decompose.procedural import generate

    catalog = yaml.safe_load((ROOT / "assets" / "objects" / "catalog.yaml").read_text())
    paths = []
    for entry in catalog["objects"]:
        mesh = generate(entry["shape"], entry["dims"])
        tm = trimesh.Trimesh(np.asarray(mesh.vertices), np.asarray(mesh.faces))
        tm.apply_translation(-tm.bounds.mean(axis=0))
        hull = tm.convex_hull
        folder = out / entry["id"]
        folder.mkdir(parents=True)
        hull.export(folder / "hull_000.obj")
        mass = float(entry.get("mass", 0.2))
        (folder / "object.xml").write_text(
            f'<mujoco model="{entry["id"]}"><compiler angle="radian" meshdir="."/>'
            '<asset><mesh name="hull_000" file="hull_000.obj"/></asset><worldbody>'
            '<body name="object"><freejoint name="object_free"/>'
            f'<geom name="hull_000" type="mesh" mesh="hull_000" group="3" mass="{mass}"'
            f' friction="{entry.get("friction", 0.8)} 0.005 0.0001"/>'
            "</body></worldbody></mujoco>"
        )
        paths.append(folder / "object.xml")
    return paths


def mesh_tip_hand(name: str, out: Path) -> Path:
    """Copy of a hand whose fingertip capsules are convex meshes; returns its hand.yaml."""
    src = load_hand_spec(name)
    tree = ET.parse(src.mjcf)
    root = tree.getroot()
    asset = root.find("asset")
    if asset is None:
        asset = ET.Element("asset")
        root.insert(1, asset)
    for geom in root.iter("geom"):
        if geom.get("type") == "capsule" and geom.get("name", "").endswith("distal_col"):
            f = np.array([float(v) for v in geom.get("fromto").split()])
            radius = float(geom.get("size"))
            caps = trimesh.creation.capsule(height=np.linalg.norm(f[3:] - f[:3]), radius=radius)
            mesh_name = geom.get("name") + "_mesh"
            verts = " ".join(f"{v:.6f}" for v in caps.vertices.ravel())
            ET.SubElement(asset, "mesh", name=mesh_name, vertex=verts)
            for key in ("fromto", "size"):
                del geom.attrib[key]
            geom.set("type", "mesh")
            geom.set("mesh", mesh_name)
            geom.set("pos", " ".join(f"{v:.6f}" for v in 0.5 * (f[:3] + f[3:])))
    (out / "hand.xml").write_text(ET.tostring(root, encoding="unicode"))
    raw = yaml.safe_load((HAND_ROOT / name / "hand.yaml").read_text())
    raw["mjcf"] = "hand.xml"
    (out / "hand.yaml").write_text(yaml.safe_dump(raw))
    return out / "hand.yaml"


def random_controls(scene, nstep: int, seed: int) -> np.ndarray:
    """(nstep, nu) ctrl: random finger targets, wrist sweeping over the object."""
    model = scene.model
    rng = np.random.default_rng(seed)
    lo, hi = model.actuator_ctrlrange[scene.actuator_ids].T.copy()
    lo[:3], hi[:3] = (-0.05, -0.05, -0.1), (0.15, 0.05, 0.0)
    lo[3:6], hi[3:6] = -0.3, 0.3
    ctrl = np.zeros((nstep, model.nu))
    hold = 25
    for start in range(0, nstep, hold):
        ctrl[start : start + hold, scene.actuator_ids] = rng.uniform(lo, hi)
    return ctrl


def measure(scene, nstep: int, seed: int = 0) -> dict:
    model = scene.model
    data = mujoco.MjData(model)
    ctrl = random_controls(scene, nstep, seed)
    pads = {b: TactilePads(scene, backend=b) for b in BACKENDS}  # numba compiles at import

    def run(backend: str | None) -> tuple[float, float, int]:
        scene.reset(data)
        field = None
        if backend is not None:
            field = pads[backend].field
            pads[backend].reset()
        t_calls, touching = 0.0, 0
        clock = time.perf_counter
        t0 = clock()
        for i in range(nstep):
            data.ctrl[:] = ctrl[i]
            mujoco.mj_step(model, data)
            if field is not None:
                t1 = clock()
                tactile = field(data)
                t_calls += clock() - t1
                touching += bool(tactile[..., 3].any())
        return clock() - t0, t_calls, touching

    # interleaved repeats, best of each, so that load from other processes hits all alike
    runs = {b: [] for b in (None, *BACKENDS)}
    for _ in range(2):
        for b in runs:
            runs[b].append(run(b))
    t_step = min(r[0] for r in runs[None])
    out = {"one_core": nstep / t_step}
    for b in BACKENDS:
        t_field, t_calls, touching = min(runs[b])
        out[b] = {
            "with_field": nstep / t_field,
            "field_us": 1e6 * t_calls / nstep,
            "field_cost": t_calls / t_step,
        }
        out["touching"] = touching / nstep
    nthread = os.cpu_count() or 1
    nbatch = 4 * nthread
    scene.reset(data)
    state = np.zeros(mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_FULLPHYSICS))
    mujoco.mj_getState(model, data, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    states = np.tile(state, (nbatch, 1))
    controls = np.stack([random_controls(scene, nstep, seed + k) for k in range(nbatch)])
    datas = [mujoco.MjData(model) for _ in range(nthread)]
    with rollout.Rollout(nthread=nthread) as pool:
        pool.rollout(model, datas, states[:1], controls[:1, :10])  # warm up the pool
        t0 = time.perf_counter()
        pool.rollout(model, datas, states, controls)
        t_roll = time.perf_counter() - t0
    out.update(rollout=nbatch * nstep / t_roll, nthread=nthread)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=4000, help="steps per measurement")
    parser.add_argument("--objects", type=Path, help="decompose objects/ directory")
    parser.add_argument("--hand", default="dexforge_right", help="shipped hand name")
    parser.add_argument("--object", help="run only this object (folder name, e.g. box)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        if args.objects:
            objects = sorted(args.objects.glob("*/object.xml"))
        else:
            objects = procedural_objects(tmp / "objects")
        if args.object:
            names = [o.parent.name for o in objects]
            if args.object not in names:
                raise SystemExit(f"unknown object {args.object!r}; valid: {', '.join(names)}")
            objects = [o for o in objects if o.parent.name == args.object]
        (tmp / "mesh_tips").mkdir()
        hands = {
            "primitive tips": load_hand_spec(args.hand),
            "mesh tips (baseline)": load_hand_spec(mesh_tip_hand(args.hand, tmp / "mesh_tips")),
        }
        print(f"MuJoCo {mujoco.__version__}, {os.cpu_count()} cores, {args.steps} steps, 2 ms")
        tactile_cols = "".join(f" {'+' + b:>8} {b + ' us':>9} {b + ' cost':>10}" for b in BACKENDS)
        header = (
            f"{'object':<14} {'hand':<22} {'steps/s 1 core':>15}{tactile_cols} "
            f"{'touching':>9} {'rollout steps/s':>16}"
        )
        print(header)
        print("-" * len(header))
        totals = {k: [] for k in hands}
        for obj in objects:
            for label, spec in hands.items():
                r = measure(build_scene(spec, obj), args.steps)
                totals[label].append(r["one_core"])
                tactile = "".join(
                    f" {r[b]['with_field']:>8,.0f} {r[b]['field_us']:>9.1f}"
                    f" {r[b]['field_cost']:>10.0%}"
                    for b in BACKENDS
                )
                print(
                    f"{obj.parent.name:<14} {label:<22} {r['one_core']:>15,.0f}{tactile} "
                    f"{r['touching']:>9.0%} "
                    f"{r['rollout']:>12,.0f} ({r['nthread']}t)"
                )
        prim, mesh = (np.mean(totals[k]) for k in hands)
        print(f"\nmean one-core rate: primitive {prim:,.0f} steps/s, mesh tips {mesh:,.0f} steps/s")
        print(f"ratio primitive / mesh-tip baseline: {prim / mesh:.2f}")


if __name__ == "__main__":
    main()
