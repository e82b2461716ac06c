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
- ``grasp``: a retention grasp: a hand fitted with every pad a few mm off the object, closed
  finger by finger to first touch; the thumb opposes the fingers that touched with their pads
  (:mod:`stages.contacts.grasp`); the others stay fitted off the object or open.
"""

from __future__ import annotations

import weakref
from collections.abc import Callable
from functools import lru_cache

import numpy as np
from scipy.spatial.transform import Rotation

from stages.contacts.faces import flat_axes
from stages.contacts.grasp import (
    PINCH_ELEVATION,
    PINCH_WIDTH,
    fit_pose,
    grasp_site,
    site_targets,
)
from stages.contacts.grasp import STANDOFFS as GRASP_STANDOFFS
from stages.contacts.grasp import TWIST as GRASP_TWIST
from stages.contacts.sample import Sample
from stages.ik import forward_points
from stages.ik.hand import hand_scene, ik_problem, wrist_from_pose
from stages.sim.scene import Scene
from stages.sim.surface import ObjectSurface

__all__ = ["pad_frames", "sample_push"]

_PUSH_ELEVATION = (0.0, np.radians(35.0))
_MIN_SPACING = 0.02  # [m] between two contacting pads' targets (pads are 13 mm wide)
_CLEAR_MARGIN = 0.001  # [m] a free finger's pad this much beyond the clearance stays fitted
_PROJECT_OUT = 0.02  # [m] step out along the normal before projecting a perturbed target


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.cross`` of two 3-vectors, the same operations without its per-call overhead."""
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


_UP = np.array([0.0, 0.0, 1.0])


def _frame(u: np.ndarray, phi: float) -> np.ndarray:
    """Wrist rotation: palm facing -u, fingers at angle phi about u. Columns (f, s, -n)."""
    n = -u
    a = _cross3(_UP, u)
    a = _unit(a) if np.linalg.norm(a) > 1e-6 else np.array([1.0, 0.0, 0.0])
    b = _unit(_cross3(n, a))
    f = np.cos(phi) * a + np.sin(phi) * b
    s = _cross3(-n, f)
    return np.stack([f, s, -n], axis=1)


@lru_cache(maxsize=16)
def _model_order(hand: str) -> np.ndarray:
    """Columns of spec.finger_joints in the model's joint order (the IK problems' order; the
    spec may list the fingers otherwise, e.g. its thumb first).  # (J,)"""
    scene = hand_scene(hand)
    model = scene.model
    adr = [model.jnt_qposadr[model.joint(j).id] for j in scene.hand.finger_joints]
    return np.argsort(adr, kind="stable")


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
    pts = forward_points(problem, np.concatenate([wrist, q[:, _model_order(hand)]], axis=1))
    n_f = problem.n_targets // 2
    centre, behind = pts[:, 0 : 2 * n_f : 2], pts[:, 1 : 2 * n_f : 2]
    return centre, (centre - behind) / 0.02


def sample_push(
    cfg,
    scene: Scene,
    surface: ObjectSurface,
    rng: np.random.Generator,
    blocked: Callable[[np.ndarray, np.ndarray], bool] | None = None,
    tries: int = 16,
) -> Sample:
    """Draw one push-mode sample (:func:`stages.contacts.draw.sample_targets` with ``push``)."""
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


@lru_cache(maxsize=8)
def _neutral_pads(hand: str) -> np.ndarray:
    """Pad centres of the neutral hand with the wrist at zero (world) [m].  # (F, 3)"""
    spec = hand_scene(hand).hand
    pads, _ = pad_frames(hand, np.zeros((1, 6)), spec.pose_vector("neutral")[None])
    pads = pads[0]
    pads.flags.writeable = False
    return pads


def _grasp_start_pose(cfg, scene, surface, rng, axes):
    """A grasp's start pose (see :mod:`stages.contacts.grasp`): the neutral hand fitted onto a
    grasp site, the placed pads ``STANDOFF`` outside the surface.

    Returns:
        Wrist (6,), finger joints (J,) (neutral; unplaced fingers open), the placed fingers
        (F,), the pad targets on the surface (F, 3) [m, object frame] with their normals, and
        whether the fingers' side is a flat face.
    """
    spec = scene.hand
    n_f = len(spec.fingers)
    thumb = spec.thumb_index
    others = np.flatnonzero(np.arange(n_f) != thumb)  # the fingers, thumb excluded
    obj_pos = scene.object_rest_pose[:3]
    site = grasp_site(surface, rng, axes)
    placed = np.ones(n_f, dtype=bool)
    if site.thumb_depth + site.finger_depth < PINCH_WIDTH:
        placed[others[2:]] = False  # a pinch: thumb, index and middle, on the upper shoulders
        lo, hi = surface.bbox
        centre = site.centre.copy()
        centre[2] = 0.5 * (lo[2] + hi[2]) + 0.5 * (hi[2] - lo[2]) * np.sin(PINCH_ELEVATION)
        site = site._replace(centre=centre)
    q = spec.pose_vector("neutral").copy()
    for i in np.flatnonzero(~placed):
        idx = spec.finger_joint_indices(spec.fingers[i].name)
        q[idx] = spec.pose_vector("open")[idx]
    local = _neutral_pads(cfg.hand) - scene.hand_pos  # wrist frame, x along the fingers, y
    # toward the thumb
    across = np.cross(site.a, [0.0, 0.0, 1.0])  # hand y when the fingers point along -a
    point, normal = site_targets(surface, site, across, local[others, 1], placed[others])
    order = np.argsort(np.r_[others, thumb])  # site_targets lists the thumb last
    point, normal = point[order], normal[order]
    goal = point + GRASP_STANDOFFS[0] * normal + obj_pos
    rot, pos = fit_pose(local[placed], goal[placed])
    twist = rng.normal(0.0, GRASP_TWIST)  # [rad] palm tilt about the grasp axis
    spin = Rotation.from_rotvec(twist * site.a).as_matrix()
    centre = goal[placed].mean(axis=0)
    rot, pos = spin @ rot, centre + spin @ (pos - centre)
    wrist = wrist_from_pose(scene, rot[None], pos[None])[0]
    return wrist, q, placed, point, normal, site.flat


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
