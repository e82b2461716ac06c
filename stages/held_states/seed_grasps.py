"""IK grasp seeds: pad placements on a ball, stick, can or mug, solved with IK.

The held_states stage reads its grasps from the contacts artifact (``grasp_source:
contacts``) or makes them here (``grasp_source: ik_seed``): configurations of the same shape
(hand action, object pose, per-finger contact points and normals) placed by a
:class:`GraspLayout` per grasped shape. A layout names, per finger, where its pad goes on the
surface (azimuth and height on a sphere or upright cylinder; position along the axis and
elevation on a lying cylinder), how much that finger's placement weighs in the IK (0: the
finger is not placed and keeps its posture reference), the initial wrist pose and the wrist
yaw. Two points per placed pad are solved by the batched IK solver
(:func:`stages.ik.solve_batched`) over the wrist and every finger joint: the pad centre on the
surface offset by ``standoff`` along the outward normal, and a point 8 mm behind the pad centre
(inside the finger) further out along the same normal, which turns the pad to face the object.

Layouts (:data:`LAYOUTS`):

- ``sphere``: a top-side grasp, four fingers fanned on the far side, the thumb opposite.
- ``cylinder`` (mug): four fingers fanned over the height of the body on the far side, the
  thumb on the near side.
- ``can``: a top-side grasp of a heavy upright can: four fingers wider apart (+-52 deg) in
  the upper half, the little finger lower, the thumb straight opposite the fingers (azimuth
  180 deg), so the thumb pushes through the can's axis and the pull of the fingers does not
  turn the can about it. With the extra squeeze of the PickCan skill (its heavier weight,
  3.4 N, needs more normal force) it lifts; mid-height wraps are out of reach of an IK that
  knows no collisions (the proximal links pass through the can's top).
- ``lying_cylinder``: the hand turned 90 deg about z, fingers across a lying stick, pads on its
  far side, the thumb pad on the near side. (The 18 mm stick is below this hand's minimum
  thumb-finger pinch aperture with pads facing: the IK misses by ~12 mm.)
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import NamedTuple

import mujoco
import numpy as np

from pipeline.registry import item_rng
from stages.held.scene import skill_scene
from stages.held.skills import get_skill
from stages.held_states.library import GraspConfigs
from stages.held_states.seed_layouts import LAYOUTS, SHAPES, GraspLayout, hand_layout
from stages.ik import IKProblem, TipTarget, solve_batched
from stages.sim.scene import Scene

__all__ = [
    "LAYOUTS",
    "SHAPES",
    "GraspLayout",
    "SeedGrasp",
    "hand_layout",
    "seed_configs",
    "seed_grasps",
    "shape_size",
]

_BEHIND = 0.008  # [m] depth of the orientation point behind the pad centre


class SeedGrasp(NamedTuple):
    """IK grasp seeds on one object (object frame = the object body at its resting pose).

    Attributes:
        hand_q: wrist (6) + finger joint targets, action order.  # (B, n_action)
        object_pose: object pose (x, y, z, qw, qx, qy, qz) the grasp was made for.  # (B, 7)
        in_contact: which fingers are placed on the object.  # (B, 5)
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


def _pad_surface(layout: GraspLayout, size, count: int, rng: np.random.Generator, n_f: int):
    """Jittered pad points and outward normals of a layout (object frame).  # (B, F, 3) x2"""
    az = np.asarray(layout.azimuth[:n_f]) + rng.normal(0.0, layout.jitter_azimuth, (count, n_f))
    h = np.asarray(layout.height[:n_f]) + rng.normal(0.0, layout.jitter_height, (count, n_f))
    if layout.shape == "sphere":
        n = np.stack([np.cos(h) * np.cos(az), np.cos(h) * np.sin(az), np.sin(h)], axis=-1)
        return size[0] * n, n
    if layout.shape == "cylinder":
        n = np.stack([np.cos(az), np.sin(az), np.zeros_like(az)], axis=-1)
        p = size[0] * n
        p[..., 2] = h * size[1]
        return p, n
    along = np.asarray(layout.along[:n_f]) * size[1]
    along = along + rng.normal(0.0, 0.05 * size[1], size=(count, n_f))
    side = np.asarray(layout.side[:n_f])
    n = np.stack([np.zeros_like(h), side * np.cos(h), np.sin(h)], axis=-1)
    p = size[0] * n
    p[..., 0] = along
    return p, n


def seed_grasps(
    scene: Scene,
    shape: str,
    size: tuple[float, ...],
    count: int,
    rng: np.random.Generator,
    standoff: float = 0.002,
    centre_offset: tuple[float, float, float] = (0.0, 0.0, 0.0),
    layout: GraspLayout | None = None,
    layout_name: str = "",
) -> SeedGrasp:
    """Solve ``count`` randomised grasps of the scene's object.

    Args:
        scene: a scene with an object.
        shape: the object's shape near the grasp (:data:`SHAPES`).
        size: (radius,) for a sphere, (radius, half_height) for a cylinder, (radius,
            half_length) for a lying cylinder [m].
        count: number of grasps.
        rng: random generator (placement jitter).
        standoff: distance of the pad centres from the surface along the normal [m] (a hand
            spec's per-finger ``seeds.<layout>.standoff`` replaces it).
        centre_offset: centre of the grasped shape in the object frame [m].  # (3,)
        layout: the pad layout, per finger role (:func:`hand_layout` puts it into the hand's
            finger order); the shape's default (:data:`LAYOUTS`) if None.
        layout_name: the :data:`LAYOUTS` name whose hand-spec overrides (``seeds``) apply
            ("": none; the shape's name when ``layout`` is None).

    Returns:
        The solved grasps (not filtered: callers check ``tip_error``).
    """
    if shape not in SHAPES:
        raise ValueError(f"shape must be one of {SHAPES}, got {shape!r}")
    if layout is None:
        layout, layout_name = LAYOUTS[shape], layout_name or shape
    if layout.shape != shape:
        raise ValueError(f"layout is for shape {layout.shape!r}, not {shape!r}")
    model, hand = scene.model, scene.hand
    layout = hand_layout(layout, hand, layout_name)
    n_f = len(hand.fingers)
    points, normals = _pad_surface(layout, size, count, rng, n_f)
    points = points + np.asarray(centre_offset)
    rest = scene.object_rest_pose
    world_pts = points + rest[:3]  # object at rest, identity orientation
    if layout.standoff:  # the spec's per-finger standoffs (F, 1), else the one for every pad
        standoff = np.asarray(layout.standoff, dtype=np.float64)[:, None]
    targets, goal, tw = _tip_goals(scene, layout, world_pts, normals, standoff)
    weight = np.asarray(layout.weight[:n_f], dtype=np.float64)
    qpos_idx = np.concatenate([scene.wrist_qpos_adr, scene.finger_qpos_adr])
    order = np.argsort(qpos_idx)
    reference, weights = _posture(scene, layout, weight)
    fixed = model.qpos0.copy()
    fixed[scene.object_qpos_adr : scene.object_qpos_adr + 7] = rest
    problem = IKProblem(
        model=model,
        qpos_indices=qpos_idx[order],
        targets=tuple(targets),
        target_weights=tw,
        posture_weights=weights[order],
        posture_reference=reference[order],
        fixed_qpos=fixed,
    )
    q0 = np.tile(reference[order], (count, 1))
    q0[:, :3] = rest[:3] + np.asarray(centre_offset) - scene.hand_pos + layout.wrist_offset
    placed = np.repeat(weight > 0, 2)
    converge = np.concatenate([placed, np.zeros(n_f, dtype=bool)])
    result = solve_batched(problem, q0, goal, max_iters=200, tol=1e-3, converge_mask=converge)
    q = np.empty_like(result.q)
    q[:, order] = result.q
    data = mujoco.MjData(model)
    actions = np.stack([scene.pose_ctrl(data, qi[6:], qi[:6]) for qi in q])
    return SeedGrasp(
        hand_q=actions,
        object_pose=np.tile(rest, (count, 1)),
        in_contact=np.tile(weight > 0, (count, 1)),
        contact_point_obj=points,
        contact_normal_obj=normals,
        tip_error=result.tip_error[:, : 2 * n_f],
    )


def _tip_goals(
    scene: Scene,
    layout: GraspLayout,
    world_pts: np.ndarray,
    normals: np.ndarray,
    standoff: float | np.ndarray,
) -> tuple[list[TipTarget], np.ndarray, np.ndarray]:
    """The IK targets of the grasps, their world goals and weights.

    Per finger, its pad centre at ``standoff`` (one, or (F, 1) per finger) off the surface
    point and a point behind the pad further out along the normal (the pad's orientation),
    then per finger its tip's parent body at the layout's guide point (out and up from the
    surface point). Unplaced fingers (weight 0) get zero weights.

    Returns:
        Targets (3 F), goals (B, 3 F, 3) [m] and target weights (3 F,) [1/m].
    """
    model, hand = scene.model, scene.hand
    n_f = len(hand.fingers)
    count = len(world_pts)
    targets = []
    for sid in scene.pad_site_ids:
        targets.append(TipTarget("site", int(sid)))
        targets.append(TipTarget("site", int(sid), np.array([0.0, 0.0, -_BEHIND])))
    weight = np.asarray(layout.weight[:n_f], dtype=np.float64)
    guide = np.asarray(layout.guide[:n_f], dtype=np.float64)
    goal = np.empty((count, 3 * n_f, 3))
    goal[:, 0 : 2 * n_f : 2] = world_pts + standoff * normals
    goal[:, 1 : 2 * n_f : 2] = world_pts + (standoff + _BEHIND) * normals
    goal[:, 2 * n_f :] = world_pts + layout.guide_out * normals
    goal[:, 2 * n_f :, 2] += layout.guide_up
    for finger in hand.fingers:
        tip = model.body(finger.tip_body).id
        targets.append(TipTarget("body", int(model.body_parentid[tip])))
    tw = np.stack([weight, np.asarray(layout.orient[:n_f]) * (weight > 0)], axis=1).reshape(-1)
    tw = np.concatenate([tw, guide * (weight > 0)])
    return targets, goal, tw


def _posture(
    scene: Scene, layout: GraspLayout, weight: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The regulariser reference (wrist 6 + joints; unplaced fingers curled by ``layout.curl``
    toward their upper limits, or toward open when negative) and its weights (unplaced fingers
    held firmly), in wrist-then-finger order.  # (6 + J,) x2"""
    model, hand = scene.model, scene.hand
    neutral = hand.pose_vector("neutral")
    posture = neutral.copy()
    if layout.curl != 0:
        lo_hi = model.jnt_range[_finger_joint_ids(scene)]
        end = lo_hi[:, 1] if layout.curl > 0 else hand.pose_vector("open")
        for i, finger in enumerate(hand.fingers):
            if weight[i] == 0:
                idx = hand.finger_joint_indices(finger.name)
                posture[idx] = neutral[idx] + abs(layout.curl) * (end[idx] - neutral[idx])
    reference = np.concatenate([np.zeros(6), posture])
    reference[3:6] = layout.wrist_rot
    weights = np.concatenate([np.full(6, 0.02), np.full(neutral.size, 0.05)])
    for i, finger in enumerate(hand.fingers):
        if weight[i] == 0:  # an unplaced finger holds its posture firmly
            weights[6 + hand.finger_joint_indices(finger.name)] = 1.0
    return reference, weights


def _finger_joint_ids(scene: Scene) -> np.ndarray:
    """Joint ids of the finger joints, hand finger-joint order.  # (J,)"""
    model = scene.model
    adr = np.asarray(scene.finger_qpos_adr)
    return np.array([int(np.flatnonzero(model.jnt_qposadr == a)[0]) for a in adr])


def seed_configs(cfg, objects: Mapping[str, Path], scene_cfg, only=None) -> dict:
    """IK seed grasps (``grasp_source: ik_seed``): ``max_attempts`` per skill's object.

    The seed of skill ``k`` is ``item_rng(cfg.seed, 2**40 + k)``, apart from every attempt seed;
    ``only``: the skills to make them for (None: all), each with the same seed as in a full run.
    """
    out = {}
    for k, name in enumerate(cfg.skills):
        skill = get_skill(name, cfg.objects.get(name))
        if only is not None and name not in only:
            continue
        if skill.object_id not in objects or skill.object_id in out:
            continue
        d = Path(objects[skill.object_id])
        extents = json.loads((d / "props.json").read_text())["extents"]
        scene = skill_scene(scene_cfg, str(d / "object.xml"))
        size = shape_size(skill.seed_shape, extents)
        rng = item_rng(cfg.seed, 2**40 + k)
        name_of_layout = skill.seed_layout or skill.seed_shape
        g = seed_grasps(
            scene,
            skill.seed_shape,
            size,
            cfg.max_attempts,
            rng,
            standoff=0.006,
            layout=LAYOUTS[name_of_layout],
            layout_name=name_of_layout,
        )
        ids = np.arange(cfg.max_attempts)
        out[skill.object_id] = GraspConfigs(ids, g.hand_q, g.object_pose, g.in_contact)
    return out
