"""Sampling of contact targets: a wrist pose around the object and per-finger surface targets.

Per sample (its own generator from ``item_seed(seed, global index)``):

1. An approach direction ``u`` from the object centre (push: near-horizontal, the side of the
   object; grasp: from the side to straight above), the palm facing ``-u``, the fingers pointing
   at a random angle about ``u``, and a finger pose between the open and neutral poses.
2. The wrist is placed so that an anchor of the hand reaches a point along ``u``: push puts the
   index/middle/ring pads ``standoff`` outside the surface; grasp puts the point between thumb
   and fingers inside the object, so the object sits between them.
3. Per finger, the nearest surface point ``s`` of its pad centre ``p`` and the displacement
   ``d = s - p``; the target is the surface point nearest to ``p + d + eps`` (Gaussian ``eps``),
   found by stepping out along the normal and projecting back, so targets stay on the surface.
4. Contacting fingers: push picks ``k`` of the five pads that are nearest and face the surface;
   grasp takes the thumb and ``k`` opposing fingers. Push-mode non-contacting fingers open.

Grasp mode on an object with flat opposing faces that fit the hand uses the opposing-face
sampler of :mod:`stages.contacts.faces` instead of steps 1-4.
"""

from __future__ import annotations

import weakref
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from stages.contacts.faces import ELEVATION as FACE_ELEVATION
from stages.contacts.faces import face_start, face_targets, flat_axes
from stages.contacts.hand import hand_scene, ik_problem, wrist_from_pose
from stages.contacts.surface import ObjectSurface
from stages.ik import forward_points
from stages.sim.scene import Scene

__all__ = ["Sample", "sample_targets"]

_PUSH_ELEVATION = (0.0, np.radians(35.0))
_GRASP_ELEVATION = (np.radians(15.0), np.radians(90.0))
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
    """
    axes = _flat_axes(surface) if mode == "grasp" else []
    for _ in range(tries):
        if axes:
            wrist, q, grasp = _face_start_pose(cfg, scene, surface, rng, axes)
        else:
            wrist, q = _start_pose(cfg, mode, scene, surface, rng)
        if blocked is None or not blocked(wrist, q):
            break
    if axes:
        return _face_sample(cfg, scene, surface, rng, wrist, q, grasp)
    return _targets(cfg, mode, scene, surface, rng, wrist, q)


_FLAT_AXES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _flat_axes(surface: ObjectSurface) -> list[tuple[int, float]]:
    if surface not in _FLAT_AXES:
        _FLAT_AXES[surface] = flat_axes(surface)
    return _FLAT_AXES[surface]


def _face_start_pose(cfg, scene, surface, rng, axes):
    """Start pose of an opposing-face grasp (see :mod:`stages.contacts.faces`)."""
    spec = scene.hand
    thumb = len(spec.fingers) - 1
    obj_pos = scene.object_rest_pose[:3]
    a, u, centre = face_start(surface, rng, axes, FACE_ELEVATION)
    f = -a
    s = np.cross(u, f)
    rot = np.stack([f, s, u], axis=1)  # fingers along -a, palm facing -u
    alpha = rng.uniform(0.3, 1.0)
    q = (1 - alpha) * spec.pose_vector("open") + alpha * spec.pose_vector("neutral")
    pads0, _ = pad_frames(cfg.hand, np.zeros((1, 6)), q[None])
    local = pads0[0] - scene.hand_pos
    anchor_local = 0.5 * (local[thumb] + local[:thumb].mean(axis=0))
    wrist_pos = obj_pos + centre - rot @ anchor_local
    wrist = wrist_from_pose(scene, rot[None], wrist_pos[None])[0]
    across_offsets = (local[:thumb] @ rot.T) @ s
    return wrist, q, (a, centre, s, across_offsets)


def _face_sample(cfg, scene, surface, rng, wrist, q, grasp) -> Sample:
    a, centre, across, offsets = grasp
    k = int(rng.integers(cfg.grasp_fingers[0], cfg.grasp_fingers[1] + 1))
    contact, point, normal = face_targets(
        surface, rng, a, centre, across, offsets, k, cfg.noise_sigma
    )
    obj_pos = scene.object_rest_pose[:3]
    spec, q = scene.hand, q.copy()
    for i in np.flatnonzero(~contact):
        idx = spec.finger_joint_indices(spec.fingers[i].name)
        q[idx] = spec.pose_vector("open")[idx]
    return Sample(wrist=wrist, q=q, contact=contact, target=point + obj_pos, normal=normal)


def _start_pose(cfg, mode, scene, surface, rng) -> tuple[np.ndarray, np.ndarray]:
    spec = scene.hand
    n_f = len(spec.fingers)
    thumb = n_f - 1
    obj_pos = scene.object_rest_pose[:3]  # identity orientation at rest
    lo, hi = surface.bbox
    centre = obj_pos + (lo + hi) / 2
    elev = _PUSH_ELEVATION if mode == "push" else _GRASP_ELEVATION
    az, el = rng.uniform(0.0, 2 * np.pi), rng.uniform(*elev)
    u = np.array([np.cos(az) * np.cos(el), np.sin(az) * np.cos(el), np.sin(el)])
    rot = _frame(u, rng.uniform(0.0, 2 * np.pi))
    alpha = rng.uniform(0.3, 1.0) if mode == "push" else rng.uniform(0.0, 1.0)
    q = (1 - alpha) * spec.pose_vector("open") + alpha * spec.pose_vector("neutral")
    pads0, _ = pad_frames(cfg.hand, np.zeros((1, 6)), q[None])
    local = pads0[0] - scene.hand_pos  # wrist frame at zero rotation
    if mode == "push":
        anchor_local = local[:3].mean(axis=0)
        reach = surface.support(u) + rng.uniform(*cfg.standoff)
    else:
        anchor_local = 0.5 * (local[thumb] + local[:2].mean(axis=0))
        reach = surface.support(u) * rng.uniform(0.0, 0.6)
    wrist_pos = centre + u * reach - rot @ anchor_local
    return wrist_from_pose(scene, rot[None], wrist_pos[None])[0], q


def _targets(cfg, mode, scene, surface, rng, wrist, q) -> Sample:
    spec = scene.hand
    n_f = len(spec.fingers)
    thumb = n_f - 1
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
    if mode == "push":
        k = rng.integers(cfg.push_fingers[0], cfg.push_fingers[1] + 1)
        order = np.argsort(score, kind="stable")
    else:
        k = rng.integers(cfg.grasp_fingers[0], cfg.grasp_fingers[1] + 1)
        contact[thumb] = True
        order = np.argsort(score[:thumb], kind="stable")
    for i in order:  # greedy: nearest first, targets at least min_spacing apart
        if contact[:thumb].sum() + (mode == "push") * contact[thumb] >= k:
            break
        chosen = proj.point[contact]
        if len(chosen) and np.linalg.norm(chosen - proj.point[i], axis=1).min() < _MIN_SPACING:
            continue
        contact[i] = True
    if mode == "push":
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
