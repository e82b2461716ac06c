"""A small hand-like MJCF model the IK tests build themselves."""

from __future__ import annotations

import mujoco
import numpy as np

from stages.ik import IKProblem

__all__ = ["FINGER_TIPS", "HAND_XML", "WRIST_JOINTS", "make_model", "make_problem", "random_q"]

WRIST_JOINTS = ("tx", "ty", "tz", "rx", "ry", "rz")
FINGER_TIPS = ("ff_tip", "mf_tip", "th_tip")


def _finger(name: str, pos: str, quat: str, n_links: int, spread_axis: str) -> str:
    """An MJCF finger: one spread hinge then ``n_links - 1`` flexion hinges with offsets."""
    xml = f'<body name="{name}0" pos="{pos}" quat="{quat}">'
    xml += f'<joint name="{name}_j0" axis="{spread_axis}" range="-0.4 0.4"/>'
    xml += '<geom type="capsule" fromto="0 0 0 0 0 0.04" size="0.008"/>'
    for i in range(1, n_links):
        # the first flexion joint has an anchor offset and a ref, to exercise jnt_pos / qpos0
        extra = ' pos="0 0.002 0.001" ref="0.1"' if i == 1 else ""
        xml += f'<body name="{name}{i}" pos="0 0 0.04">'
        xml += f'<joint name="{name}_j{i}" axis="1 0 0" range="-0.2 1.6"{extra}/>'
        xml += '<geom type="capsule" fromto="0 0 0 0 0 0.03" size="0.007"/>'
    xml += f'<site name="{name}_tip" pos="0 -0.006 0.03"/>'
    xml += "</body>" * n_links
    return xml


HAND_XML = f"""
<mujoco model="ik_test_hand">
  <compiler angle="radian" autolimits="true"/>
  <worldbody>
    <geom name="table" type="plane" size="1 1 0.01"/>
    <body name="object" pos="0.3 0 0.05">
      <freejoint name="object_free"/>
      <geom type="box" size="0.03 0.03 0.03"/>
    </body>
    <body name="wrist" pos="0 0 0.3" quat="0.9238795 0 0.3826834 0">
      <joint name="tx" type="slide" axis="1 0 0" range="-0.3 0.3"/>
      <joint name="ty" type="slide" axis="0 1 0" range="-0.3 0.3"/>
      <joint name="tz" type="slide" axis="0 0 1" range="-0.3 0.3"/>
      <joint name="rx" axis="1 0 0" range="-3.1416 3.1416"/>
      <joint name="ry" axis="0 1 0" range="-3.1416 3.1416"/>
      <joint name="rz" axis="0 0 1" range="-3.1416 3.1416"/>
      <geom type="box" size="0.04 0.01 0.05"/>
      <body name="palm" pos="0 0 0.05" quat="0.7071068 0 0 0.7071068">
        {_finger("ff", "0.02 0 0.0", "1 0 0 0", 4, "0 1 0")}
        {_finger("mf", "-0.02 0 0.005", "1 0 0 0", 4, "0 1 0")}
        {_finger("th", "0.03 -0.02 -0.03", "0.9238795 0 0.3826834 0", 3, "0.3 0.2 1")}
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def make_model() -> mujoco.MjModel:
    """Compile the test hand (6-DoF wrist, 3 fingers, a free-floating object)."""
    return mujoco.MjModel.from_xml_string(HAND_XML)


def hand_joint_names(model: mujoco.MjModel) -> list[str]:
    """All hinge/slide joints of the hand, in dof order."""
    names = [model.joint(j).name for j in range(model.njnt)]
    return [n for n in names if n != "object_free"]


def make_problem(model: mujoco.MjModel, posture: float = 1e-3, **kwargs) -> IKProblem:
    """The IK problem over every hand joint, with the three tip sites as targets."""
    joints = hand_joint_names(model)
    return IKProblem.from_names(
        model, joints, FINGER_TIPS, posture_weights=np.full(len(joints), posture), **kwargs
    )


def random_q(problem: IKProblem, rng: np.random.Generator, batch: int, margin: float = 0.0):
    """Uniform random joint values inside the limits (wrist hinges within +-1 rad)."""
    lower = np.maximum(problem.lower, -1.0) + margin
    upper = np.minimum(problem.upper, 1.0) - margin
    return rng.uniform(lower, upper, size=(batch, problem.n_dof))
