"""The Pinocchio model of a compiled MuJoCo tree (``stages.ik.pin_model.pin_tree``).

Checked against MuJoCo (body poses of ``mj_kinematics``, the mass matrix of ``mj_fullM`` with
its armature) on a model with every joint kind (free, ball, hinge and slide with anchors and a
``ref``, a welded body, several joints on one body), and against Pinocchio's own MJCF parser
(``pin.buildModelFromMJCF``) on dexforge's right hand and the Menagerie Shadow Hand. The parser
of pinocchio 4.1.0 drops the world placement of the top-level body (the Menagerie forearm's
``quat="0 1 0 1"``), so poses are compared relative to that body; the mass matrix does not
depend on it. (One reason the stages convert the compiled model rather than parse the MJCF.)
"""

import os
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from stages.ik.pin_model import pin_tree
from tests.stages.shadow_hand import shadow_hand_dir

TOL = 1e-9
REPO = Path(__file__).resolve().parents[3]
REPO_HAND = "assets/hands/dexforge_right/dexforge_right.xml"

ALL_KINDS = """
<mujoco>
  <compiler angle="radian"/>
  <worldbody>
    <body name="floating" pos="0.1 0.2 0.3">
      <freejoint/>
      <geom type="box" size="0.02 0.03 0.04" mass="0.3"/>
      <body name="ball" pos="0 0 0.05" quat="0.9 0.1 0.3 0.2">
        <joint name="ball" type="ball" pos="0.01 0 0.02" armature="0.01"/>
        <geom type="capsule" fromto="0 0 0 0 0 0.06" size="0.01" mass="0.1"/>
      </body>
    </body>
    <body name="arm" pos="-0.2 0 0.4" quat="0.7 0 0.7 0.1">
      <joint name="slide" type="slide" axis="0.3 0.4 0.5" ref="0.02" armature="0.05"/>
      <joint name="hinge" axis="0 1 0" pos="0 0.01 0.03" ref="0.3" armature="0.002"/>
      <geom type="box" size="0.05 0.01 0.01" pos="0.05 0 0" mass="0.4"/>
      <body name="welded" pos="0.1 0 0" euler="0.1 0.2 0.3">
        <geom type="sphere" size="0.02" pos="0.01 0 0" mass="0.2"/>
        <body name="tip" pos="0.03 0 0">
          <joint name="tip" axis="1 0 1" pos="0.004 0 0"/>
          <geom type="box" size="0.01 0.02 0.005" pos="0 0.02 0" mass="0.05"/>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def _random_qpos(model, rng):
    qpos = model.qpos0.copy()
    for j in range(model.njnt):
        adr = model.jnt_qposadr[j]
        kind = model.jnt_type[j]
        if kind == mujoco.mjtJoint.mjJNT_FREE:
            qpos[adr : adr + 3] = rng.normal(0.0, 0.3, 3)
            qpos[adr + 3 : adr + 7] = rng.normal(size=4)  # not normalised: MuJoCo normalises
        elif kind == mujoco.mjtJoint.mjJNT_BALL:
            qpos[adr : adr + 4] = rng.normal(size=4)
        else:
            lo, hi = model.jnt_range[j] if model.jnt_limited[j] else (-np.pi, np.pi)
            qpos[adr] = rng.uniform(max(lo, -np.pi), min(hi, np.pi))
    return qpos


def _poses(tree, data):
    return {b: data.oMi[j] * tree.body_in_joint[b] for b, j in tree.body_joint.items() if b}


def _mass_matrix(model, data):
    full = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, full)
    return full


def test_every_joint_kind_matches_mujoco():
    model = mujoco.MjModel.from_xml_string(ALL_KINDS)
    tree = pin_tree(model)
    assert tree.model.nv == model.nv and sorted(tree.dof_rows) == list(range(model.nv))
    data, pdata = mujoco.MjData(model), tree.model.createData()
    rng = np.random.default_rng(5)
    for _ in range(8):
        data.qpos[:] = _random_qpos(model, rng)
        mujoco.mj_forward(model, data)
        q = tree.q_of(data.qpos)
        pin.forwardKinematics(tree.model, pdata, q)
        for body, pose in _poses(tree, pdata).items():
            np.testing.assert_allclose(pose.translation, data.xpos[body], atol=TOL)
            np.testing.assert_allclose(pose.rotation.ravel(), data.xmat[body], atol=TOL)
        mass = pin.crba(tree.model, pdata, q)
        mass = np.triu(mass) + np.triu(mass, 1).T
        # a free joint's linear velocity: MuJoCo's in the world, Pinocchio's in the body frame
        to_pin = np.eye(model.nv)
        free = model.body("floating").id
        to_pin[:3, :3] = data.xmat[free].reshape(3, 3).T
        rows = tree.dof_rows
        np.testing.assert_allclose(
            to_pin.T @ mass @ to_pin, _mass_matrix(model, data)[np.ix_(rows, rows)], atol=TOL
        )


def _parsed_rows(parsed, model):
    """MuJoCo dof rows of the parsed model's v rows (it merges a body's joints into one
    composite joint named ``Composite_<first joint>``)."""
    rows = np.zeros(parsed.nv, dtype=int)
    for i in range(1, parsed.njoints):
        name = parsed.names[i]
        first = model.joint(name.removeprefix("Composite_")).id
        body = model.jnt_bodyid[first]
        joints = range(model.body_jntadr[body], model.body_jntadr[body] + model.body_jntnum[body])
        joint = parsed.joints[i]
        rows[joint.idx_v : joint.idx_v + joint.nv] = model.jnt_dofadr[list(joints)]
    return rows


def check_against_parser(path: str) -> None:
    """Body poses (relative to the top-level body) and mass matrices of ``pin_tree`` and of
    ``pin.buildModelFromMJCF`` agree on random configurations (raises if not)."""
    model = mujoco.MjModel.from_xml_path(path)
    tree, parsed = pin_tree(model), pin.buildModelFromMJCF(path)
    rows = _parsed_rows(parsed, model)
    top = int(np.flatnonzero(model.body_parentid == 0)[1])  # body 0 is its own parent
    pdata, qdata = tree.model.createData(), parsed.createData()
    rng = np.random.default_rng(9)
    for _ in range(5):
        qpos = _random_qpos(model, rng)
        q = tree.q_of(qpos)
        q_parsed = (qpos - model.qpos0)[model.jnt_qposadr[model.dof_jntid[rows]]]
        pin.forwardKinematics(tree.model, pdata, q)
        pin.framesForwardKinematics(parsed, qdata, q_parsed)
        ours = _poses(tree, pdata)
        theirs = {b: qdata.oMf[parsed.getFrameId(model.body(b).name, pin.BODY)] for b in ours}
        for body in ours:
            mine, other = ours[top].actInv(ours[body]), theirs[top].actInv(theirs[body])
            np.testing.assert_allclose(mine.homogeneous, other.homogeneous, atol=TOL)
        mass = np.triu(pin.crba(tree.model, pdata, q))  # rows in MuJoCo dof order
        mass_parsed = np.triu(pin.crba(parsed, qdata, q_parsed))
        assert list(tree.dof_rows) == sorted(tree.dof_rows)
        order = np.argsort(rows)
        np.testing.assert_allclose(mass, np.triu(mass_parsed[np.ix_(order, order)]), atol=TOL)


@pytest.mark.slow
def test_agrees_with_pinocchios_mjcf_parser():
    """dexforge's right hand, and the Menagerie hand when present, in one fresh interpreter
    that imports pinocchio first: once coacd (1.0.14) is loaded, as ``import stages`` does,
    ``buildModelFromMJCF`` raises ``RuntimeError: std::bad_cast``."""
    paths = [str(REPO / REPO_HAND)]
    folder = shadow_hand_dir()
    if folder is not None:
        paths.append(str(folder / "right_hand.xml"))
    code = (
        "import pinocchio\n"
        "from tests.stages.ik.test_pin_model import check_against_parser\n"
        f"for path in {paths!r}:\n"
        "    check_against_parser(path)\n"
        "    print('agrees:', path)\n"
    )
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=REPO, env=env, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.count("agrees:") == len(paths)


def test_a_base_body_is_the_universe():
    model = mujoco.MjModel.from_xml_string(ALL_KINDS)
    arm = model.body("arm").id
    tree = pin_tree(model, arm)
    assert [model.joint(int(j)).name for j in tree.mj_joints] == ["tip"]
    assert set(tree.body_joint) == {arm, model.body("welded").id, model.body("tip").id}
    with pytest.raises(ValueError, match=r"base body 99 out of range; valid: 0\.\."):
        pin_tree(model, 99)
