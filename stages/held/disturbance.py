"""The disturbance test of a held state (as in DexGraspBench), shared by the stages that make
held-state libraries (held_states from scripted grasps, held_policy from the frozen Task-A
policies): restore the held state and push the object with an external force along +x, -x,
+y, -y, +z, -z in turn (each from the held state) for a fixed time; the grasp passes when in
every direction the object moves less than ``max_translation`` and turns less than
``max_rotation_deg``.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol

import mujoco
import numpy as np

from stages.held.fingers import object_pose, rotation_angle
from stages.held.states import restore_state
from stages.sim.scene import Scene

__all__ = [
    "DIRECTIONS",
    "DIRECTION_NAMES",
    "DisturbanceResult",
    "DisturbanceSettings",
    "disturbance_test",
]

DIRECTIONS = np.array(
    [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.float64
)
"""The six disturbance directions (world frame), in test order."""

DIRECTION_NAMES = ("+x", "-x", "+y", "-y", "+z", "-z")
"""Their names (a failed test's rejection reason: ``disturbance_<name>``)."""


class DisturbanceSettings(Protocol):
    """What the test reads of its parameters (held_states' ``DisturbanceParams``)."""

    force_scale: float  # push magnitude in units of the object's weight
    seconds: float  # duration of each push [s]
    max_translation: float  # pass: object moves less than this per push [m]
    max_rotation_deg: float  # pass: object turns less than this per push [deg]


class DisturbanceResult(NamedTuple):
    """Result of :func:`disturbance_test`.

    Attributes:
        passed: every direction passed.
        translation: object displacement per direction [m].  # (6,)
        rotation: object rotation per direction [rad].  # (6,)
        failed_direction: index into :data:`DIRECTIONS` of the first failure, or -1.
    """

    passed: bool
    translation: np.ndarray
    rotation: np.ndarray
    failed_direction: int


def disturbance_test(
    scene: Scene,
    data: mujoco.MjData,
    state: np.ndarray,
    params: DisturbanceSettings,
    force_scale: float = 1.0,
    on_step=None,
) -> DisturbanceResult:
    """Push the held object along each of the six directions from a held state.

    Args:
        scene: the scene the state belongs to.
        data: scratch data of the scene (overwritten).
        state: held state (:data:`stages.held.states.STATE_SPEC`).  # (n_state,)
        params: force, duration and pass thresholds.
        force_scale: multiplies the force (the re-check uses a slightly different force).
        on_step: called with ``data`` after every simulation step (e.g. an MCAP recorder);
            it must not change ``data``.

    Returns:
        Translation and rotation per direction and whether all passed. Directions are all
        run (no early exit), so the result table is complete.
    """
    body = scene.object_body_id
    mass = float(scene.model.body_subtreemass[body])
    magnitude = params.force_scale * mass * float(np.linalg.norm(scene.model.opt.gravity))
    steps = max(1, int(round(params.seconds / scene.model.opt.timestep)))
    trans, rot = np.zeros(len(DIRECTIONS)), np.zeros(len(DIRECTIONS))
    for k, direction in enumerate(DIRECTIONS):
        restore_state(scene.model, data, state)
        start = object_pose(scene, data)
        data.xfrc_applied[body, :3] = force_scale * magnitude * direction
        for _ in range(steps):
            mujoco.mj_step(scene.model, data)
            if on_step is not None:
                on_step(data)
        end = object_pose(scene, data)
        data.xfrc_applied[body] = 0.0
        trans[k] = np.linalg.norm(end[:3] - start[:3])
        rot[k] = rotation_angle(start[3:], end[3:])
    ok = (trans < params.max_translation) & (rot < np.deg2rad(params.max_rotation_deg))
    failed = int(np.argmin(ok)) if not ok.all() else -1
    return DisturbanceResult(bool(ok.all()), trans, rot, failed)
