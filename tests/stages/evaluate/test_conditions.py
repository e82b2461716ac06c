"""The conditions: heavy objects (mass and inertia only), tactile noise (tactile inputs only,
its own seed stream), the condition items (the grid's tasks) and their settings' errors."""

from pathlib import Path

import mujoco
import numpy as np
import pytest

from stages.evaluate import conditions, tasks
from stages.evaluate.config import EvaluateConfig
from stages.relocation.harness import Chunk, Simulation
from stages.sim.hand_spec import load_hand_spec
from stages.sim.scene import build_scene
from stages.train.streams import STREAMS, stream_rng

BOX = """<mujoco model="box"><compiler angle="radian" meshdir="."/><worldbody>
<body name="object"><freejoint name="object_free"/>
<inertial pos="0 0 0.005" mass="{mass}" diaginertia="{inertia}"/>
<geom name="visual" type="box" size="0.03 0.03 0.05" group="2" contype="0" conaffinity="0"
      density="0"/>
<geom name="hull_000" type="box" size="0.03 0.02 0.04" pos="0 0 0.01" group="3" density="0"
      friction="0.9 0.005 0.0001"/></body></worldbody></mujoco>"""
INERTIA = np.array([2e-4, 3e-4, 1e-4])


def _box(tmp: Path, name: str, mass: float, inertia: np.ndarray) -> Path:
    path = tmp / name / "object.xml"
    path.parent.mkdir()
    path.write_text(BOX.format(mass=repr(mass), inertia=" ".join(repr(float(x)) for x in inertia)))
    return path


def _arrays(model: mujoco.MjModel) -> dict[str, np.ndarray]:
    out = {}
    for name in dir(model):
        value = getattr(model, name, None) if not name.startswith("_") else None
        if isinstance(value, np.ndarray) and value.dtype.kind in "fiu":
            out[name] = np.array(value)
    for name in dir(model.stat):
        if not name.startswith("_") and isinstance(getattr(model.stat, name), float | np.ndarray):
            out[f"stat.{name}"] = np.array(getattr(model.stat, name))
    return out


@pytest.fixture(scope="module")
def hand():
    return load_hand_spec("dexforge_right")


def test_heavy_scales_the_objects_mass_and_inertia_and_equals_the_heavy_mjcf(hand, tmp_path):
    base = build_scene(hand, _box(tmp_path, "a", 0.2, INERTIA))
    scaled = build_scene(hand, _box(tmp_path, "b", 0.2, INERTIA))
    compiled = build_scene(hand, _box(tmp_path, "c", 0.6, 3 * INERTIA))
    conditions.scale_object_mass(scaled, 3.0)
    b, body = base.model, base.object_body_id
    s = scaled.model
    assert s.body_mass[body] == pytest.approx(3 * b.body_mass[body], rel=1e-12)
    np.testing.assert_allclose(s.body_inertia[body], 3 * INERTIA, rtol=1e-12)
    others = np.arange(b.nbody) != body
    np.testing.assert_array_equal(s.body_mass[others], b.body_mass[others])
    np.testing.assert_array_equal(s.body_inertia[others], b.body_inertia[others])
    a_base, a_scaled = _arrays(b), _arrays(s)
    for name in a_base:  # geometry, joints, centre of mass, contacts: as compiled
        if name.startswith(("geom_", "mesh_", "jnt_", "actuator_gain")) or name in (
            "body_pos",
            "body_quat",
            "body_ipos",
            "body_iquat",
            "qpos0",
        ):
            np.testing.assert_array_equal(a_scaled[name], a_base[name], err_msg=name)
    # and every field, derived constants included, is the model compiled with 3x mass/inertia
    a_compiled = _arrays(compiled.model)
    assert set(a_compiled) == set(a_scaled)
    for name, v in a_compiled.items():
        np.testing.assert_allclose(a_scaled[name], v, rtol=1e-9, atol=1e-15, err_msg=name)
    assert any(not np.array_equal(a_scaled[n], a_base[n]) for n in a_base if "invweight" in n)


def test_heavy_rejects_a_scale_that_is_not_positive(hand, tmp_path):
    scene = build_scene(hand, _box(tmp_path, "a", 0.2, INERTIA))
    for bad in (0.0, -1.0):
        with pytest.raises(ValueError, match="must be > 0"):
            conditions.scale_object_mass(scene, bad)
    assert scene.model.body_mass[scene.object_body_id] == pytest.approx(0.2)


def _history(hand, tmp_path, n=4):
    scene = build_scene(hand, _box(tmp_path, "h", 0.2, INERTIA))
    sim = Simulation(scene, 20.0, 0.002)
    sim.place(np.concatenate([np.zeros(6), scene.hand.pose_vector("open")]), 0.0)
    frames = [sim.observe()]
    for _ in range(n - 1):
        sim.step(frames[-1]["observation.finger_joints"], frames[-1]["observation.wrist"])
        frames.append(sim.observe())
    return frames


def _recorder():
    seen = []

    def plan(history, goal):
        seen.append([{k: np.array(v) for k, v in f.items()} for f in history])
        return Chunk(np.zeros((2, 3)), np.zeros((2, 6)))

    return plan, seen


def test_noise_touches_exactly_the_tactile_inputs_once_per_frame(hand, tmp_path):
    frames = _history(hand, tmp_path)
    f_n = len(frames[0]["observation.force"])
    scales = conditions.TactileScales(np.linspace(1e-3, 2e-3, f_n), np.array([3e-3, 1e-3, 2e-3]))
    plan, seen = _recorder()
    noisy = conditions.NoisyTactile(plan, 0.2, scales, np.random.default_rng(5))
    kept = [{k: np.array(v) for k, v in f.items()} for f in frames]
    noisy(frames[:2], np.zeros(3))
    noisy(frames, np.zeros(3))
    for f, k in zip(frames, kept, strict=True):  # the rollout's own frames are untouched
        assert all(np.array_equal(f[n], k[n]) for n in f)
    assert [len(h) for h in seen] == [2, 4]
    for i in range(2):  # a frame keeps its noise when re-planned on
        for n in seen[0][i]:
            np.testing.assert_array_equal(seen[0][i][n], seen[1][i][n])
    z_force, z_tac = [], []
    for got, true in zip(seen[1], frames, strict=True):
        for n in true:
            if n not in ("observation.force", "observation.tactile"):
                np.testing.assert_array_equal(got[n], true[n], err_msg=n)
                assert got[n].dtype == true[n].dtype
        np.testing.assert_array_equal(
            got["observation.tactile"][..., 3], true["observation.tactile"][..., 3]
        )
        z_force.append(
            (got["observation.force"] - true["observation.force"]) / (0.2 * scales.force)
        )
        d = got["observation.tactile"][..., :3] - true["observation.tactile"][..., :3]
        z_tac.append(d / (0.2 * scales.tactile))
    z = np.concatenate([np.ravel(z_force), np.ravel(z_tac)])
    assert np.all(z != 0) and abs(z.mean()) < 0.1 and abs(z.std() - 1) < 0.1
    # the draws: per frame the force proxies, then the field's three channels, in frame order
    rng = np.random.default_rng(5)
    np.testing.assert_allclose(z_force[0], rng.standard_normal(f_n), rtol=1e-6)
    np.testing.assert_allclose(z_tac[0], rng.standard_normal(z_tac[0].shape), rtol=1e-6)


def test_zero_noise_is_the_grids_planner_itself_and_noise_has_its_own_stream():
    cfg = EvaluateConfig()
    item = tasks.plan_items(cfg, ["bowl"])[7]
    plan, _ = _recorder()
    assert conditions.noisy_planner(plan, item, cfg, {}) is plan  # no wrapper, no tafonet read
    assert "evaluate.tactile_noise" in STREAMS


def test_the_noise_stream_is_disjoint_from_every_training_stream():
    training = [n for n in STREAMS if not n.startswith("evaluate.")]
    assert {"demo.goal", "expert.goal", "dagger.goal", "dagger.sample"} <= set(training)
    draws = {
        (n, s, k): stream_rng(s, n, k).bit_generator.random_raw()
        for n in training
        for s in range(3)
        for k in range(40)
    }
    noise = {
        stream_rng(s, "evaluate.tactile_noise", k).bit_generator.random_raw()
        for s in range(3)
        for k in range(40)
    }
    assert len(noise) == 120 and not noise & set(draws.values())


def test_condition_items_rerun_the_grids_tasks_after_the_grid():
    cfg = EvaluateConfig(
        methods=("closed_loop", "no_shear", "scripted"),
        episodes_per_cell=4,
        mass_scales=(1.0, 3.0, 2.0),
        heavy_methods=("no_shear", "scripted"),
        heavy_episodes_per_cell=2,
        tactile_noise=(0.0, 0.1),
        noise_methods=("closed_loop",),
        noise_episodes_per_cell=3,
    )
    objects = ("bowl", "mug")
    grid = {(i.method, i.friction, i.bin, i.episode): i for i in tasks.plan_items(cfg, objects)}
    items = conditions.condition_items(cfg, objects)
    cells = 2 * cfg.n_bins
    assert len(items) == 2 * 2 * cells * 2 + 1 * cells * 3
    for it in items:
        base = grid[(it.method, it.friction, it.bin, it.episode)]
        assert (it.task, it.object_id, it.distance_bin) == (
            base.task,
            base.object_id,
            base.distance_bin,
        )
        assert (it.mass_scale != 1.0) != (it.tactile_noise != 0.0)  # one condition at a time
        assert conditions.condition_suffix(it)
    heavy = [it for it in items if it.mass_scale != 1.0]
    assert {it.mass_scale for it in heavy} == {3.0, 2.0} and max(it.episode for it in heavy) == 1
    assert {it.method for it in heavy} == {"no_shear", "scripted"}
    noisy = [it for it in items if it.tactile_noise]
    assert {it.method for it in noisy} == {"closed_loop"} and max(it.episode for it in noisy) == 2
    assert conditions.condition_suffix(grid[("closed_loop", "A", 0, 0)]) == ""


@pytest.mark.parametrize(
    ("over", "message"),
    [
        ({"tactile_noise": (0.0, -0.1)}, "evaluate.tactile_noise: -0.1 is out of range"),
        (
            {"mass_scales": (1.0, 0.0)},
            "evaluate.mass_scales: 0.0 is not valid; each scale must be > 0",
        ),
        ({"mass_scales": (-3.0,)}, "evaluate.mass_scales: -3.0 is out of range"),
        ({"heavy_methods": ("teleport",)}, "evaluate.heavy_methods: 'teleport' is not valid"),
        ({"noise_methods": ("teleport",)}, "evaluate.noise_methods: 'teleport' is not valid"),
        ({"noise_methods": ("closed_loop", "closed_loop")}, r"must be distinct methods"),
        ({"noise_methods": ("scripted",)}, "have no learned planner that reads tactile input"),
        (
            {"heavy_episodes_per_cell": 7},
            "heavy_episodes_per_cell=7 exceeds evaluate.episodes_per_cell=6",
        ),
        ({"tactile_noise": (0.1, 0.1)}, "must be distinct values"),
    ],
)
def test_bad_condition_settings_are_one_line_errors(over, message):
    with pytest.raises(ValueError, match=message) as err:
        EvaluateConfig(**over)
    assert "\n" not in str(err.value)
