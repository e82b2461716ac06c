"""Sampling of contact targets: a wrist pose around the object and per-finger surface targets.

Per sample (its own generator from ``item_seed(seed, global index)``):

- ``push``: an approach direction ``u`` from the object centre (near-horizontal, the side of
  the object), the palm facing ``-u``, the fingers at a random angle about ``u``, a finger pose
  between the open and neutral poses; the wrist placed so the index/middle/ring pads are
  ``standoff`` outside the surface. Per finger, the nearest surface point ``s`` of its pad
  centre ``p`` and the displacement ``d = s - p``; the target is the surface point nearest to
  ``p + d + eps`` (Gaussian ``eps``), found by stepping out along the normal and projecting
  back, so targets stay on the surface. ``k`` of the five pads that are nearest and face the
  surface touch; the other fingers open.
- ``grasp``: a retention grasp, the thumb opposing ``k`` fingers across the object or across
  a thin rim (:mod:`stages.contacts.grasp`); the fingers that do not touch open.
"""

from __future__ import annotations

import weakref
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from scipy.spatial.transform import Rotation

from stages.contacts.faces import flat_axes
from stages.contacts.grasp import STANDOFF as GRASP_STANDOFF
from stages.contacts.grasp import TWIST as GRASP_TWIST
from stages.contacts.grasp import closed_pose, fit_pose, grasp_site, site_targets, squeezable
from stages.contacts.hand import hand_scene, ik_problem, wrist_from_pose
from stages.contacts.surface import ObjectSurface
from stages.ik import forward_points
from stages.sim.scene import Scene

__all__ = ["Sample", "sample_targets"]

_PUSH_ELEVATION = (0.0, np.radians(35.0))
_MIN_SPACING = 0.02  # [m] between two contacting pads' targets (pads are 13 mm wide)
_PROJECT_OUT = 0.02  # [m] step out along the normal before projecting a perturbed target


class Sample(NamedTuple):
    """One sampled contact problem.

    Attributes:
        wrist: sampled wrist joint values (start and regulariser reference).  # (6,)
        q: finger joints at the start, spec.finger_joints order [rad].  # (J,)
        contact: which fingers must touch.  # (F,)
        target: pad-centre target per finger, world [m] (unused where not contacting).  # (F, 3)
        normal: outward surface normal at the target, world.  # (F, 3)
    """

    wrist: np.ndarray
    q: np.ndarray
    contact: np.ndarray
    target: np.ndarray
    normal: np.ndarray


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _frame(u: np.ndarray, phi: float) -> np.ndarray:
    """Wrist rotation: palm facing -u, fingers at angle phi about u. Columns (f, s, -n)."""
    n = -u
    a = np.cross([0.0, 0.0, 1.0], u)
    a = _unit(a) if np.linalg.norm(a) > 1e-6 else np.array([1.0, 0.0, 0.0])
    b = _unit(np.cross(n, a))
    f = np.cos(phi) * a + np.sin(phi) * b
    s = np.cross(-n, f)
    return np.stack([f, s, -n], axis=1)


def _all_fingers(hand: str):
    spec = hand_scene(hand).hand
    return ik_problem(hand, tuple(range(len(spec.fingers))), 0.02, 1.0, 1.0, 1.0, 0.0)


def pad_frames(hand: str, wrist: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pad centres and pad normals (pad z) in the world for full hand configurations.

    Args:
        hand: hand name.
        wrist: wrist joint values.  # (B, 6)
        q: finger joints, spec.finger_joints order [rad].  # (B, J)

    Returns:
        Pad centres (B, F, 3) [m] and unit normals (B, F, 3).
    """
    problem = _all_fingers(hand)
    pts = forward_points(problem, np.concatenate([wrist, q], axis=1))
    n_f = problem.n_targets // 2
    centre, behind = pts[:, 0 : 2 * n_f : 2], pts[:, 1 : 2 * n_f : 2]
    return centre, (centre - behind) / 0.02


def sample_targets(
    cfg,
    mode: str,
    scene: Scene,
    surface: ObjectSurface,
    rng: np.random.Generator,
    blocked: Callable[[np.ndarray, np.ndarray], bool] | None = None,
    tries: int = 16,
    acceptor=None,
) -> Sample:
    """Draw one sample (see the module docstring).

    Args:
        cfg: the contacts config.
        mode: "push" or "grasp".
        scene: the object scene (object at rest; defines the object frame).
        surface: surface queries of the object.
        rng: the sample's generator.
        blocked: ``blocked(wrist, q)`` is True for a start pose that is plainly infeasible
            (the hand in the table or deep in the object); such wrist poses are redrawn.
        tries: most wrist poses drawn before the last one is kept anyway.
        acceptor: the object scene's :class:`stages.contacts.acceptance.Acceptor` (grasp mode
            closes the fingers with its collision queries); built here if None.
    """
    if mode == "grasp":
        if acceptor is None:
            from stages.contacts.acceptance import Acceptor

            acceptor = Acceptor(cfg, scene, surface)
        axes = _flat_axes(surface)
        for attempt in range(tries):
            wrist = _grasp_start_pose(cfg, scene, surface, rng, axes)
            last = attempt == tries - 1
            if not last and blocked is not None and blocked(wrist, scene.hand.pose_vector("open")):
                continue
            q, reach, on_tip = _close(scene, acceptor, wrist)
            on_tip &= _on_side(cfg, scene, surface, wrist, q)
            if on_tip[-1] and on_tip[:-1].any():
                break
        return _grasp_sample(cfg, scene, surface, rng, wrist, q, reach, on_tip)
    for _ in range(tries):
        wrist, q = _push_start_pose(cfg, scene, surface, rng)
        if blocked is None or not blocked(wrist, q):
            break
    return _push_targets(cfg, scene, surface, rng, wrist, q)


_FLAT_AXES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _flat_axes(surface: ObjectSurface) -> list[tuple[int, float]]:
    if surface not in _FLAT_AXES:
        _FLAT_AXES[surface] = flat_axes(surface)
    return _FLAT_AXES[surface]


def _grasp_start_pose(cfg, scene, surface, rng, axes) -> np.ndarray:
    """Wrist of a grasp's start pose (see :mod:`stages.contacts.grasp`): the neutral hand
    fitted onto a grasp site, pads ``STANDOFF`` outside the surface.  # (6,)"""
    spec = scene.hand
    thumb = len(spec.fingers) - 1
    obj_pos = scene.object_rest_pose[:3]
    site = grasp_site(surface, rng, axes)
    pads0, _ = pad_frames(cfg.hand, np.zeros((1, 6)), spec.pose_vector("neutral")[None])
    local = pads0[0] - scene.hand_pos  # wrist frame, x along the fingers, y toward the thumb
    across = np.cross([0.0, 0.0, 1.0], site.a)  # hand y when the fingers point along -a
    point, normal = site_targets(surface, site, across, local[:thumb, 1])
    goal = point + GRASP_STANDOFF * normal + obj_pos
    rot, pos = fit_pose(local, goal)
    twist = rng.normal(0.0, GRASP_TWIST)  # [rad] palm tilt about the grasp axis
    spin = Rotation.from_rotvec(twist * site.a).as_matrix()
    centre = goal.mean(axis=0)
    rot, pos = spin @ rot, centre + spin @ (pos - centre)
    return wrist_from_pose(scene, rot[None], pos[None])[0]


def _close(scene, acceptor, wrist):
    """Close every finger from the open pose until it touches (in finger order).

    Returns:
        Finger joints (J,), each finger's path fraction at the touch (F,) and whether the
        tip body touched first (F,).
    """
    spec = scene.hand
    n_f = len(spec.fingers)
    limits = scene.model.jnt_range[[scene.model.joint(j).id for j in spec.finger_joints]]
    closed = closed_pose(spec, limits)
    q = spec.pose_vector("open").copy()
    reach = np.ones(n_f)
    on_tip = np.zeros(n_f, dtype=bool)
    for i in range(n_f):
        reach[i], on_tip[i] = acceptor.first_touch(wrist, q, i, closed)
        idx = spec.finger_joint_indices(spec.fingers[i].name)
        q[idx] = q[idx] + reach[i] * (closed[idx] - q[idx])
    return q, reach, on_tip


def _on_side(cfg, scene, surface, wrist, q) -> np.ndarray:
    """Whether each pad's nearest surface point is on a squeezable side wall.  # (F,)"""
    pads, _ = pad_frames(cfg.hand, wrist[None], q[None])
    near = surface.nearest(pads[0] - scene.object_rest_pose[:3])
    return squeezable(near.normal)


def _grasp_sample(cfg, scene, surface, rng, wrist, q, reach, on_tip) -> Sample:
    """The thumb and the fingers whose tips touched (at most ``k``, the first to touch) make
    the grasp; their targets are the surface points nearest their pads (perturbed)."""
    spec = scene.hand
    n_f = len(spec.fingers)
    thumb = n_f - 1
    obj_pos = scene.object_rest_pose[:3]
    q = q.copy()
    k = int(rng.integers(cfg.grasp_fingers[0], cfg.grasp_fingers[1] + 1))
    fingers = np.flatnonzero(on_tip[:thumb])
    fingers = fingers[np.argsort(reach[fingers], kind="stable")][:k]
    contact = np.zeros(n_f, dtype=bool)
    contact[fingers] = True
    contact[thumb] = True
    for i in np.flatnonzero(~contact):
        idx = spec.finger_joint_indices(spec.fingers[i].name)
        q[idx] = spec.pose_vector("open")[idx]
    pads, _ = pad_frames(cfg.hand, wrist[None], q[None])
    rel = pads[0] - obj_pos
    near = surface.nearest(rel)
    perturbed = near.point + rng.normal(0.0, cfg.grasp_noise_sigma, size=rel.shape)
    proj = surface.nearest(perturbed + _PROJECT_OUT * near.normal)
    target = proj.point + obj_pos
    return Sample(wrist=wrist, q=q, contact=contact, target=target, normal=proj.normal)


def _push_start_pose(cfg, scene, surface, rng) -> tuple[np.ndarray, np.ndarray]:
    spec = scene.hand
    obj_pos = scene.object_rest_pose[:3]  # identity orientation at rest
    lo, hi = surface.bbox
    centre = obj_pos + (lo + hi) / 2
    az, el = rng.uniform(0.0, 2 * np.pi), rng.uniform(*_PUSH_ELEVATION)
    u = np.array([np.cos(az) * np.cos(el), np.sin(az) * np.cos(el), np.sin(el)])
    rot = _frame(u, rng.uniform(0.0, 2 * np.pi))
    alpha = rng.uniform(0.3, 1.0)
    q = (1 - alpha) * spec.pose_vector("open") + alpha * spec.pose_vector("neutral")
    pads0, _ = pad_frames(cfg.hand, np.zeros((1, 6)), q[None])
    local = pads0[0] - scene.hand_pos  # wrist frame at zero rotation
    anchor_local = local[:3].mean(axis=0)
    reach = surface.support(u) + rng.uniform(*cfg.standoff)
    wrist_pos = centre + u * reach - rot @ anchor_local
    return wrist_from_pose(scene, rot[None], wrist_pos[None])[0], q


def _push_targets(cfg, scene, surface, rng, wrist, q) -> Sample:
    spec = scene.hand
    n_f = len(spec.fingers)
    obj_pos = scene.object_rest_pose[:3]
    q = q.copy()
    pads, pad_n = pad_frames(cfg.hand, wrist[None], q[None])
    pads, pad_n = pads[0], pad_n[0]
    near = surface.nearest(pads - obj_pos)
    facing = np.einsum("fk,fk->f", pad_n, near.normal)  # -1: pad faces the surface
    score = np.abs(near.distance) + 0.02 * (1.0 + facing)
    d = near.point - (pads - obj_pos)
    perturbed = pads - obj_pos + d + rng.normal(0.0, cfg.noise_sigma, size=d.shape)
    proj = surface.nearest(perturbed + _PROJECT_OUT * near.normal)
    contact = np.zeros(n_f, dtype=bool)
    k = rng.integers(cfg.push_fingers[0], cfg.push_fingers[1] + 1)
    order = np.argsort(score, kind="stable")
    for i in order:  # greedy: nearest first, targets at least min_spacing apart
        if contact.sum() >= k:
            break
        chosen = proj.point[contact]
        if len(chosen) and np.linalg.norm(chosen - proj.point[i], axis=1).min() < _MIN_SPACING:
            continue
        contact[i] = True
    for i in np.flatnonzero(~contact):
        idx = spec.finger_joint_indices(spec.fingers[i].name)
        q[idx] = spec.pose_vector("open")[idx]
    return Sample(
        wrist=wrist,
        q=q,
        contact=contact,
        target=proj.point + obj_pos,
        normal=proj.normal,
    )
