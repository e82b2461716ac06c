"""Tests of stages.sim.mcap.contacts: contact forces from MuJoCo and their arrows."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from foxglove.messages import SceneUpdate

from stages.sim.mcap.contacts import (
    ContactMarkerError,
    ContactMarkers,
    arrow_quaternions,
    contact_update,
    contacts_from_data,
)
from tests.stages.sim.mcap.checks import decode_as

XML = """
<mujoco>
  <option timestep="0.002"/>
  <worldbody>
    <geom name="floor" type="plane" size="1 1 .1"/>
    <body name="box" pos="0 0 .05">
      <freejoint/>
      <geom type="box" size=".03 .02 .01" mass="0.4"/>
    </body>
    <body name="lid" pos="0 0 .1">
      <freejoint/>
      <geom type="box" size=".01 .01 .01" mass="0.1"/>
    </body>
  </worldbody>
</mujoco>
"""


@pytest.fixture(scope="module")
def settled() -> tuple[mujoco.MjModel, mujoco.MjData]:
    """A lid resting on a box resting on the floor."""
    model = mujoco.MjModel.from_xml_string(XML)
    data = mujoco.MjData(model)
    for _ in range(1500):
        mujoco.mj_step(model, data)
    assert np.abs(data.qvel).max() < 1e-3  # at rest
    return model, data


def total_force(markers: ContactMarkers) -> np.ndarray:
    return (markers.normals * markers.magnitudes[:, None]).sum(axis=0)


def test_forces_on_filtered_bodies_balance_gravity(settled):
    model, data = settled
    g = -model.opt.gravity[2]
    box, lid = model.body("box").id, model.body("lid").id
    # Forces acting on the lid hold up its weight; normals point into the lid (up).
    on_lid = contacts_from_data(model, data, body_filter=[lid])
    np.testing.assert_allclose(total_force(on_lid), [0, 0, 0.1 * g], atol=2e-3)
    assert (on_lid.normals[:, 2] > 0.99).all()
    # On the box: the floor pushes up (0.5 g), the lid pushes down (0.1 g).
    on_box = contacts_from_data(model, data, body_filter=[box])
    assert len(on_box.magnitudes) == data.ncon
    np.testing.assert_allclose(total_force(on_box), [0, 0, 0.4 * g], atol=5e-3)
    assert set(np.sign(on_box.normals[:, 2]).tolist()) == {-1.0, 1.0}
    # Without a filter every contact is kept with MuJoCo's normal (geom1 -> geom2).
    every = contacts_from_data(model, data)
    np.testing.assert_allclose(every.normals, data.contact.frame[: data.ncon, :3])
    np.testing.assert_allclose(every.positions, data.contact.pos[: data.ncon])
    assert (every.magnitudes > 0).all()


def test_filter_without_contacts_is_empty(settled):
    model, data = settled
    none = contacts_from_data(model, data, body_filter=[])
    assert none.positions.shape == (0, 3) and none.magnitudes.shape == (0,)
    with pytest.raises(ContactMarkerError, match="body_filter"):
        contacts_from_data(model, data, body_filter=[99])


def test_arrow_quaternions_rotate_x_onto_normals():
    rng = np.random.default_rng(3)
    normals = np.vstack([rng.normal(size=(20, 3)), [[-1, 0, 0], [1, 0, 0], [0, 0, -2]]])
    quats = arrow_quaternions(normals)  # (N, 4) x-y-z-w
    for q, n in zip(quats, normals, strict=True):
        out = np.zeros(3)
        mujoco.mju_rotVecQuat(out, np.array([1.0, 0, 0]), np.array([q[3], q[0], q[1], q[2]]))
        np.testing.assert_allclose(out, n / np.linalg.norm(n), atol=1e-12)


def test_contact_update_draws_dots_and_scaled_arrows():
    markers = ContactMarkers(
        positions=np.array([[0, 0, 0], [1, 0, 0], [np.nan, 0, 0]]),
        normals=np.array([[0, 0, 1], [0, 1, 0], [0, 0, 1]]),
        magnitudes=np.array([2.0, 0.0, 1.0]),
    )
    update = contact_update(markers, "world", 1_000_000_005, arrow_scale=0.05)
    (entity,) = decode_as(SceneUpdate, update)["entities"]
    assert entity["frame_id"] == "world" and entity["id"] == "contacts"
    assert entity["timestamp"] == {"seconds": 1, "nanos": 5}
    assert len(entity["spheres"]) == 2  # the NaN contact is dropped
    assert [vec(s["pose"]["position"]) for s in entity["spheres"]] == [[0, 0, 0], [1, 0, 0]]
    assert entity["spheres"][0]["size"] == {"x": 0.006, "y": 0.006, "z": 0.006}
    assert entity["spheres"][0]["pose"]["orientation"] == {"w": 1.0}
    (arrow,) = entity["arrows"]  # the zero-force contact gets no arrow
    assert arrow["shaft_length"] + arrow["head_length"] == pytest.approx(0.1)
    assert arrow["head_length"] == pytest.approx(0.01)
    assert arrow["pose"]["orientation"]["y"] == pytest.approx(-np.sqrt(0.5))  # +x turned to +z
    assert arrow["color"] == {"r": 1.0, "g": 0.45, "a": 1.0}  # zero fields are omitted
    empty = decode_as(SceneUpdate, contact_update(None, "world", 0, 0.05))
    assert empty["entities"] == [{"timestamp": {}, "frame_id": "world", "id": "contacts"}]
    with pytest.raises(ContactMarkerError, match="equal lengths"):
        contact_update(markers._replace(magnitudes=np.ones(2)), "world", 0, 0.05)


def vec(v: dict) -> list[float]:
    return [v.get("x", 0.0), v.get("y", 0.0), v.get("z", 0.0)]
