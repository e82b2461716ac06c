"""IK grasp seeds: thumb-opposed pad placements on a ball, stick, can or mug, solved with IK.

The held_states stage reads its grasps from the contacts artifact. This module makes grasp-mode
configurations of the same shape (hand action, object pose, per-finger contact points and
normals) without that stage, for tests, benchmarks and development: the fingers' pads go on the
far side of the object (+x in the world, the direction the fingers point), the thumb's pad on
the near side, each pad facing the surface. Two points per pad are placed by the batched IK
solver (:func:`stages.ik.solve_batched`) over the wrist and every finger joint: the pad centre
on the surface offset by ``standoff`` along the outward normal, and a point 8 mm behind the pad
centre (inside the finger) further out along the same normal, which turns the pad to face the
object.
"""

from __future__ import annotations

from typing import NamedTuple

import mujoco
import numpy as np

from stages.ik import IKProblem, TipTarget, solve_batched
from stages.sim.scene import Scene

__all__ = ["SHAPES", "SeedGrasp", "seed_grasps", "shape_size"]

SHAPES = ("sphere", "cylinder", "lying_cylinder")
"""Grasped shapes: a sphere, an upright (z-axis) cylinder, a cylinder lying along x."""

_BEHIND = 0.008  # [m] depth of the orientation point behind the pad centre


class SeedGrasp(NamedTuple):
    """IK grasp seeds on one object (object frame = the object body at its resting pose).

    Attributes:
        hand_q: wrist (6) + finger actuator targets, action order.  # (B, n_action)
        object_pose: object pose (x, y, z, qw, qx, qy, qz) the grasp was made for.  # (B, 7)
        in_contact: which fingers touch the object.  # (B, 5)
        contact_point_obj: pad contact points in the object frame [m].  # (B, 5, 3)
        contact_normal_obj: outward surface normals there (object frame).  # (B, 5, 3)
        tip_error: IK distance of every placed point to its target [m].  # (B, 10)
    """

    hand_q: np.ndarray
    object_pose: np.ndarray
    in_contact: np.ndarray
    contact_point_obj: np.ndarray
    contact_normal_obj: np.ndarray
    tip_error: np.ndarray


def _surface(shape: str, size: tuple[float, ...], angles: np.ndarray, heights: np.ndarray):
    """Surface points and outward normals of a sphere or z-axis cylinder (object frame).

    Args:
        shape: "sphere" or "cylinder".
        size: (radius,) or (radius, half_height) [m].
        angles: azimuth of each point about z [rad].  # (B, 5)
        heights: height of each point: elevation [rad] for a sphere, z [m] for a cylinder.

    Returns:
        points, normals.  # (B, 5, 3) each
    """
    if shape == "sphere":
        n = np.stack(
            [
                np.cos(heights) * np.cos(angles),
                np.cos(heights) * np.sin(angles),
                np.sin(heights),
            ],
            axis=-1,
        )
        return size[0] * n, n
    n = np.stack([np.cos(angles), np.sin(angles), np.zeros_like(angles)], axis=-1)
    p = size[0] * n
    p[..., 2] = heights
    return p, n


def shape_size(shape: str, extents) -> tuple[float, ...]:
    """Seed-shape size from an object's bounding-box extents (x, y, z) [m].

    A sphere's radius is half its x extent; an upright cylinder's radius is half its smaller
    horizontal extent (a mug's handle does not count) and its half height half the z extent;
    a lying cylinder (axis x) has radius half the y extent and half length half the x extent.
    """
    ex, ey, ez = (float(v) for v in extents)
    if shape == "sphere":
        return (ex / 2,)
    if shape == "cylinder":
        return (min(ex, ey) / 2, ez / 2)
    if shape == "lying_cylinder":
        return (ey / 2, ex / 2)
    raise ValueError(f"shape must be one of {SHAPES}, got {shape!r}")


def seed_grasps(
    scene: Scene,
    shape: str,
    size: tuple[float, ...],
    count: int,
    rng: np.random.Generator,
    standoff: float = 0.002,
    centre_offset: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> SeedGrasp:
    """Solve ``count`` randomised thumb-opposed grasps of the scene's object.

    Args:
        scene: a scene with an object.
        shape: the object's shape near the grasp, "sphere" or "cylinder" (axis along z).
        size: (radius,) for a sphere, (radius, half_height) for a cylinder [m].
        count: number of grasps.
        rng: random generator (azimuth and height jitter).
        standoff: distance of the pad centres from the surface along the normal [m].
        centre_offset: centre of the grasped shape in the object frame [m].  # (3,)

    Returns:
        The solved grasps (not filtered: callers check ``tip_error``).
    """
    if shape not in SHAPES:
        raise ValueError(f"shape must be one of {SHAPES}, got {shape!r}")
    model, hand = scene.model, scene.hand
    n_f = len(hand.fingers)
    # fingers fan out on the far (+x) side, little finger lowest; the thumb sits on the near side
    base_angle = np.array([0.85, 0.28, -0.28, -0.85, np.pi - 0.35])[:n_f]
    angles = base_angle + rng.normal(0.0, 0.08, size=(count, n_f))
    wrist_yaw, orient_thumb = 0.0, 0.5
    if shape == "lying_cylinder":
        # the hand turns 90 deg about z: fingers across the stick from -y, pads on its +y side
        wrist_yaw, orient_thumb = np.pi / 2, 0.0
        half = size[1]
        along = np.array([-0.4, -0.15, 0.1, 0.35, -0.1])[:n_f] * half
        along = along + rng.normal(0.0, 0.05 * half, size=(count, n_f))
        elev = np.array([0.5, 0.45, 0.45, 0.5, 0.5])[:n_f] + rng.normal(0, 0.08, (count, n_f))
        side = np.array([1.0, 1.0, 1.0, 1.0, -1.0])[:n_f]
        normals = np.stack([np.zeros_like(elev), side * np.cos(elev), np.sin(elev)], axis=-1)
        points = size[0] * normals
        points[..., 0] = along
    elif shape == "sphere":
        heights = np.array([0.25, 0.2, 0.2, 0.25, 0.05])[:n_f] + rng.normal(0, 0.08, (count, n_f))
    else:
        half = size[1]
        heights = np.array([0.35, 0.15, -0.05, -0.25, 0.1])[:n_f] * half
        heights = heights + rng.normal(0.0, 0.08 * half, size=(count, n_f))
    if shape != "lying_cylinder":
        points, normals = _surface(shape, size, angles, heights)
    points = points + np.asarray(centre_offset)
    rest = scene.object_rest_pose
    world_pts = points + rest[:3]  # object at rest, identity orientation
    targets = []
    for sid in scene.pad_site_ids:
        targets.append(TipTarget("site", int(sid)))
        targets.append(TipTarget("site", int(sid), np.array([0.0, 0.0, -_BEHIND])))
    goal = np.empty((count, 2 * n_f, 3))
    goal[:, 0::2] = world_pts + standoff * normals
    goal[:, 1::2] = world_pts + (standoff + _BEHIND) * normals
    qpos_idx = np.concatenate([scene.wrist_qpos_adr, scene.finger_qpos_adr])
    order = np.argsort(qpos_idx)
    neutral = hand.pose_vector("neutral")
    reference = np.concatenate([np.zeros(6), neutral])
    weights = np.concatenate([np.full(6, 0.02), np.full(neutral.size, 0.05)])
    fixed = model.qpos0.copy()
    fixed[scene.object_qpos_adr : scene.object_qpos_adr + 7] = rest
    problem = IKProblem(
        model=model,
        qpos_indices=qpos_idx[order],
        targets=tuple(targets),
        target_weights=np.concatenate([np.tile([1.0, 0.5], n_f - 1), [2.0, orient_thumb]]),
        posture_weights=weights[order],
        posture_reference=reference[order],
        fixed_qpos=fixed,
    )
    q0 = np.tile(reference[order], (count, 1))
    q0[:, :3] = rest[:3] - scene.hand_pos + np.array([-0.06, 0.0, 0.05])  # palm above, behind
    if wrist_yaw:
        q0[:, :3] = rest[:3] - scene.hand_pos + np.array([0.0, -0.06, 0.05])
        q0[:, int(np.flatnonzero(order == 5)[0])] = wrist_yaw
    result = solve_batched(problem, q0, goal, max_iters=200, tol=1e-3)
    q = np.empty_like(result.q)
    q[:, order] = result.q
    data = mujoco.MjData(model)
    actions = np.stack([scene.pose_ctrl(data, qi[6:], qi[:6]) for qi in q])
    return SeedGrasp(
        hand_q=actions,
        object_pose=np.tile(rest, (count, 1)),
        in_contact=np.ones((count, n_f), dtype=bool),
        contact_point_obj=points,
        contact_normal_obj=normals,
        tip_error=result.tip_error,
    )
