"""Tests of stages.sim.tactile: zero without contact, monotone in pressing, shear when sliding."""

import pickle
from pathlib import Path
from types import SimpleNamespace

import mujoco
import numpy as np
import pytest

from stages.sim import tactile
from stages.sim.hand_spec import load_hand_spec
from stages.sim.scene import build_scene
from stages.sim.tactile import BACKENDS, TactileError, TactilePads, default_backend

BOX = """<mujoco model="small_box"><compiler angle="radian" meshdir="."/><worldbody>
<body name="object"><freejoint name="object_free"/>
<inertial pos="0 0 0" mass="0.5" diaginertia="1e-4 1e-4 1e-4"/>
<geom name="hull_000" type="box" size="0.012 0.012 0.02" group="3" density="0"
      friction="0.8 0.005 0.0001"/></body></worldbody></mujoco>"""


@pytest.fixture(scope="module", params=["dexforge_right", "dexforge_left"])
def pressing(request, tmp_path_factory):
    """Scene with a small box right under the index pad (y mirrored for the left hand)."""
    path = tmp_path_factory.mktemp("box") / "object.xml"
    path.write_text(BOX)
    spec = load_hand_spec(request.param)
    y = 0.033 if spec.side == "right" else -0.033
    scene = build_scene(spec, Path(path), object_xy=(0.036, y))
    return scene


@pytest.fixture(params=BACKENDS)
def backend(request):
    """Every tactile backend: each must give the documented field."""
    return request.param


def _settle(scene, data, pads, steps):
    for _ in range(steps):
        mujoco.mj_step(scene.model, data)
        field = pads.field(data)
    return field


def _gap(scene, data):
    """Height of the index pad above the box top [m]."""
    return data.site_xpos[scene.pad_site_ids[0], 2] - (scene.object_rest_pose[2] + 0.02)


def test_zero_without_contact(pressing, backend):
    data = mujoco.MjData(pressing.model)
    pressing.reset(data)
    pads = TactilePads(pressing, backend=backend)
    field = _settle(pressing, data, pads, 100)
    assert field.shape == (5, 33, 4)
    assert not field.any()
    assert not pads.finger_forces(data).any()


def test_depth_and_force_grow_monotonically_with_pressing(pressing, backend):
    data = mujoco.MjData(pressing.model)
    pressing.reset(data)
    pads = TactilePads(pressing, backend=backend)
    gap, base = _gap(pressing, data), data.ctrl.copy()
    depths, forces = [], []
    for extra in (0.001, 0.003, 0.006, 0.01):
        data.ctrl[:] = base
        data.ctrl[pressing.actuator_ids[2]] = -(gap + extra)
        field = _settle(pressing, data, pads, 300)
        depths.append(field[0, :, 0].max())
        forces.append(pads.finger_forces(data)[0])
        assert np.array_equal(field[..., 3] > 0, field[..., 0] > 0)
        assert not field[1:4].any()  # only the index finger touches the box
    assert depths[0] > 0 and forces[0] > 0
    assert np.all(np.diff(depths) > 0), depths
    assert np.all(np.diff(forces) > 0), forces
    assert depths[-1] < 0.003  # sub-millimetre soft contact, not a tunnel through the box
    # the wrist pushes with kp * offset: the measured force must be of that order
    assert 1.0 < forces[-1] < 1500 * 0.01 * 1.5


def test_pressing_flat_depth_matches_contact_penetration(pressing, backend):
    data = mujoco.MjData(pressing.model)
    pressing.reset(data)
    pads = TactilePads(pressing, backend=backend)
    data.ctrl[pressing.actuator_ids[2]] = -(_gap(pressing, data) + 0.002)
    field = _settle(pressing, data, pads, 300)
    pad_geom = mujoco.mj_name2id(pressing.model, mujoco.mjtObj.mjOBJ_GEOM, "ffpad")
    con = data.contact
    dist = [con.dist[i] for i in range(data.ncon) if pad_geom in con.geom[i]]
    assert dist
    np.testing.assert_allclose(field[0, :, 0].max(), -min(dist), rtol=0.2)


def test_shear_when_sliding_and_reset(pressing, backend):
    data = mujoco.MjData(pressing.model)
    pressing.reset(data)
    pads = TactilePads(pressing, backend=backend)
    data.ctrl[pressing.actuator_ids[2]] = -(_gap(pressing, data) + 0.004)
    field = _settle(pressing, data, pads, 300)
    touching = field[0, :, 3] > 0
    pressed = field[0, touching, 1].mean()  # the compliant finger drags a little while pressing
    assert abs(pressed) < 1e-3
    x_act = pressing.actuator_ids[0]
    for _ in range(150):  # drag the pad along +x (its own x axis, toward the fingertip)
        data.ctrl[x_act] += 5e-5
        field = _settle(pressing, data, pads, 1)
    touching = field[0, :, 3] > 0
    assert touching.sum() > 10
    shear = field[0, touching, 1:3]
    # the surface point stays behind the moving marker: negative pad-x shear, capped
    assert shear[:, 0].mean() < min(pressed - 5e-4, -1e-3)
    assert np.abs(shear[:, 1]).mean() < 0.3 * np.abs(shear[:, 0]).mean()
    assert np.linalg.norm(shear, axis=1).max() <= pressing.hand.pad.max_shear + 1e-9
    pads.reset()
    fresh = pads.field(data)
    assert np.abs(fresh[..., 1:3]).max() < 1e-12  # a new episode starts from fresh touch points


def test_backend_is_validated_and_numba_is_the_default(pressing):
    with pytest.raises(TactileError, match="numba.*numpy"):
        TactilePads(pressing, backend="cuda")
    pytest.importorskip("numba")
    assert default_backend() == "numba"
    assert TactilePads(pressing).backend == "numba"


def test_without_numba_the_default_falls_back_to_numpy(pressing, monkeypatch):
    monkeypatch.setattr(tactile, "_numba_kernel", lambda: ImportError("No module named 'numba'"))
    with pytest.warns(RuntimeWarning, match="numpy backend"):
        assert TactilePads(pressing).backend == "numpy"
    with pytest.raises(TactileError, match="'numba' is unavailable"):
        TactilePads(pressing, backend="numba")


def test_backends_agree_on_one_contact_in_contiguous_arrays(pressing):
    """A lone contact gives C-contiguous (1, k) arrays instead of strided views of mjContact."""
    data = mujoco.MjData(pressing.model)
    pressing.reset(data)
    data.ctrl[pressing.actuator_ids[2]] = -(_gap(pressing, data) + 0.003)
    _settle(pressing, data, TactilePads(pressing, backend="numpy"), 300)
    pad_geom = mujoco.mj_name2id(pressing.model, mujoco.mjtObj.mjOBJ_GEOM, "ffpad")
    c = next(i for i in range(data.ncon) if pad_geom in data.contact.geom[i])
    con = data.contact
    one = SimpleNamespace(
        ncon=1,
        contact=SimpleNamespace(
            **{k: np.array(getattr(con, k)[c : c + 1]) for k in ("geom", "pos", "frame", "dist")}
        ),
        **{k: getattr(data, k) for k in ("site_xpos", "site_xmat", "xpos", "xmat")},
    )
    pads = [TactilePads(pressing, backend=b) for b in BACKENDS]
    pads += [pickle.loads(pickle.dumps(p)) for p in pads]  # e.g. sent to a worker process
    fields = [p.field(one) for p in pads]
    assert [p.backend for p in pads] == [*BACKENDS, *BACKENDS]
    assert fields[0][0, :, 3].sum() > 5  # the pad contact covers several markers
    for other in fields[1:]:
        np.testing.assert_allclose(other, fields[0], rtol=0, atol=1e-12)


SPHERE = """<mujoco model="small_ball"><compiler angle="radian"/><worldbody>
<body name="object"><freejoint name="object_free"/>
<geom name="hull_000" type="sphere" size="0.03" group="3" mass="0.3"
      friction="0.8 0.005 0.0001"/></body></worldbody></mujoco>"""


class ReferenceField:
    """The documented tactile field, written out contact by contact and marker by marker."""

    def __init__(self, pads):
        self.pads = pads
        self.anchors = {}  # (finger, marker) -> (body, touch point in the body frame)

    def __call__(self, data):
        pads, model = self.pads, self.pads.model
        out = np.zeros(pads.shape)
        anchors = {}
        for f in range(pads.n_fingers):
            site = pads.site_ids[f]
            rot, origin = data.site_xmat[site].reshape(3, 3), data.site_xpos[site]
            for i, marker in enumerate(pads.markers):
                w = origin + rot @ marker
                best, best_body = 0.0, -1
                for c in range(data.ncon):
                    con = data.contact[c]
                    normal = con.frame[:3]  # from geom1 to geom2
                    for side in (0, 1):
                        if pads.geom_finger[con.geom[side]] != f:
                            continue
                        other = con.geom[1 - side]
                        # the other geom's surface point, and its outward normal (toward the pad)
                        if side == 0:
                            surf, up = con.pos + 0.5 * con.dist * normal, -normal
                        else:
                            surf, up = con.pos - 0.5 * con.dist * normal, normal
                        height = (w - surf) @ up
                        tangential2 = (w - surf) @ (w - surf) - height**2
                        if tangential2 <= pads.pad.contact_radius**2 and -height > best:
                            best, best_body = -height, model.geom_bodyid[other]
                if best_body < 0:
                    continue
                out[f, i, 0], out[f, i, 3] = best, 1.0
                xb, rb = data.xpos[best_body], data.xmat[best_body].reshape(3, 3)
                body, local = self.anchors.get((f, i), (-1, None))
                if body != best_body:
                    local = rb.T @ (w - xb)
                disp = rot.T @ (xb + rb @ local - w)  # touch point - marker, pad frame
                norm = np.hypot(disp[0], disp[1])
                if norm > pads.pad.max_shear:
                    disp[:2] *= pads.pad.max_shear / norm
                    local = rb.T @ (w + rot @ disp - xb)
                anchors[(f, i)] = (best_body, local)
                out[f, i, 1:3] = disp[:2]
        self.anchors = anchors
        return out


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("shape", [BOX, SPHERE], ids=["box", "sphere"])
def test_fast_field_matches_reference_on_random_contacts(shape, backend, tmp_path):
    path = tmp_path / "object.xml"
    path.write_text(shape)
    scene = build_scene(load_hand_spec("dexforge_right"), path, object_xy=(0.036, 0.033))
    model, data = scene.model, mujoco.MjData(scene.model)
    rng = np.random.default_rng(7)
    lo, hi = model.actuator_ctrlrange[scene.actuator_ids].T
    touched = slipped = 0
    for _ in range(4):
        scene.reset(data)
        pads = TactilePads(scene, backend=backend)
        ref = ReferenceField(pads)
        base = data.ctrl.copy()
        gap = _gap(scene, data)
        for step in range(60):
            if step % 15 == 0:  # new random target: press down at a random pose
                data.ctrl[:] = base
                act = scene.actuator_ids
                data.ctrl[act[:2]] += rng.uniform(-0.02, 0.02, 2)
                data.ctrl[act[2]] = -(gap + rng.uniform(0.0, 0.015))
                data.ctrl[act[3:6]] = rng.uniform(-0.3, 0.3, 3)
                data.ctrl[act[6:]] = rng.uniform(lo[6:], hi[6:]) * 0.5
            mujoco.mj_step(model, data)
            fast, slow = pads.field(data), ref(data)
            np.testing.assert_allclose(fast, slow, rtol=0, atol=1e-9)
            touched += int(slow[..., 3].sum())
            slipped += int(
                (np.hypot(slow[..., 1], slow[..., 2]) > 0.999 * pads.pad.max_shear).sum()
            )
    assert touched > 500 and slipped > 20, (touched, slipped)  # the situations were not trivial
