"""Post-processing of the contact-building policy's placements: pads projected onto the object.

The contact policy samples a whole hand configuration; a few millimetres to centimetres off in
28 dimensions and its pads hover beside the object or sink into it. This step keeps the
policy's choice of *which* pads touch and *where* (the pads within ``reach`` of the surface, or
the nearest one), moves each of those pad targets to the nearest point of the actual object's
surface (``press`` inside it, so the pad carries a small normal force), and re-solves the hand
with the batched IK of synthesize's labels (:func:`stages.ik.hand.hand_ik_problem`),
regularised toward the sampled configuration (the wrist weighs more than the fingers, so
mostly the fingers move). Pads that
are not meant to touch are free. It is part of the contact-building method, not of the harness.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import NamedTuple

import mujoco
import numpy as np

from stages.ik import solve_batched
from stages.ik.hand import HandIK, HandWeights, hand_ik_problem
from stages.sim.scene import Scene
from stages.sim.surface import ObjectSurface

__all__ = ["PLACEMENT_WEIGHTS", "PadProjector", "Pinch", "Projection"]

PLACEMENT_WEIGHTS = HandWeights(wrist_weight=0.05, finger_weight=1e-3)
"""The IK regulariser of the placement (synthesize's default ``wrist_weight`` and
``finger_weight``, which the placement was tuned with; not read from the synthesize config)."""


class Projection(NamedTuple):
    """Projected placements."""

    hands: np.ndarray  # (B, 6 + J) wrist 6 + finger joints
    touching: np.ndarray  # (B, F) bool: pads projected onto the surface
    tip_error: np.ndarray  # (B,) largest distance of a projected pad to its target [m]


class Pinch(NamedTuple):
    """Kinematic pinch check of a placement (object at rest)."""

    thumb: bool  # the thumb's pad (the spec's thumb, wherever it is listed) is on the surface
    fingers: int  # other pads on the surface
    opposition: float  # cos between the thumb's outward normal and the touching fingers' mean
    #                    (-1: squeezing straight at each other; 1 without a thumb or finger)

    @property
    def ok(self) -> bool:
        """The thumb and at least one finger on the surface, squeezing against each other
        within 60 deg (a caging pinch that can carry a normal load)."""
        return self.thumb and self.fingers >= 1 and self.opposition < -0.5


@functools.lru_cache(maxsize=8)
def _surface(object_xml: str) -> ObjectSurface:
    return ObjectSurface(object_xml)


class PadProjector:
    """Projects placements' pads onto one object at its rest pose.

    Args:
        scene: the evaluation scene (object at ``object_rest_pose``).
        object_xml: the object's MJCF (decompose artifact).
        reach: pads closer to the surface than this are meant to touch [m].
        press: depth of the pad targets inside the surface [m].
        iterations: IK iterations.

    Attributes:
        thumb: the thumb's pad index (the scene's hand spec's ``thumb_index``: any finger).
        others: the other fingers' pad indices, in finger order.  # (F-1,)
    """

    def __init__(
        self,
        scene: Scene,
        object_xml: Path | str,
        reach: float = 0.03,
        press: float = 0.001,
        iterations: int = 60,
    ):
        if reach <= 0 or press < 0 or iterations < 1:
            raise ValueError(
                f"need reach > 0 [m], press >= 0 [m], iterations >= 1; "
                f"got {reach}, {press}, {iterations}"
            )
        self.scene, self.reach, self.press, self.iterations = scene, reach, press, iterations
        self.surface = _surface(str(object_xml))
        self.ik: HandIK = hand_ik_problem(scene, PLACEMENT_WEIGHTS)
        n_f = len(scene.pad_site_ids)
        self.thumb = scene.hand.thumb_index  # the spec's thumb, in pad (finger) order
        self.others = np.delete(np.arange(n_f), self.thumb)  # the other fingers, in order
        self.data = mujoco.MjData(scene.model)
        rest = np.asarray(scene.object_rest_pose, dtype=np.float64)
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, rest[3:])
        self.obj_pos, self.obj_rot = rest[:3], rot.reshape(3, 3)

    def pads(self, hand: np.ndarray) -> np.ndarray:
        """World pad positions of a placement (wrist 6 + joints) [m].  # (F, 3)"""
        s, d = self.scene, self.data
        d.qpos[s.wrist_qpos_adr], d.qpos[s.finger_qpos_adr] = hand[:6], hand[6:]
        mujoco.mj_kinematics(s.model, d)
        return d.site_xpos[s.pad_site_ids].copy()

    def pinch(self, hand: np.ndarray, touch: float = 0.005) -> Pinch:
        """Whether placement ``hand`` pinches the object: pads within ``touch`` [m] of its
        surface (either side) count as on it; the thumb is the spec's (:attr:`thumb`)."""
        local = (self.pads(np.asarray(hand, dtype=np.float64)) - self.obj_pos) @ self.obj_rot
        near = self.surface.nearest(local, distmax=1.0)
        on = np.abs(near.distance) < touch
        thumb, fingers = on[self.thumb], on[self.others]
        if not (thumb and fingers.any()):
            return Pinch(bool(thumb), int(fingers.sum()), 1.0)
        n_f = near.normal[self.others][fingers].mean(axis=0)
        n_f = n_f / max(float(np.linalg.norm(n_f)), 1e-9)
        return Pinch(True, int(fingers.sum()), float(near.normal[self.thumb] @ n_f))

    def project(self, hands: np.ndarray) -> Projection:
        """Projected placements of ``hands`` (B, 6 + J)."""
        hands = np.asarray(hands, dtype=np.float64)
        b = len(hands)
        pads = np.stack([self.pads(h) for h in hands])  # (B, F, 3)
        f = pads.shape[1]
        local = (pads.reshape(-1, 3) - self.obj_pos) @ self.obj_rot  # object frame
        near = self.surface.nearest(local, distmax=1.0)
        dist = near.distance.reshape(b, f)
        touch = dist < self.reach
        touch[np.arange(b), np.argmin(dist, axis=1)] = True  # at least the nearest pad
        target_local = near.point - self.press * near.normal  # (B F, 3)
        targets = (target_local @ self.obj_rot.T + self.obj_pos).reshape(b, f, 3)
        targets = np.where(touch[..., None], targets, pads)
        q0 = hands[:, self.ik.qpos_order]
        res = solve_batched(
            self.ik.problem,
            q0.copy(),
            targets,
            max_iters=self.iterations,
            tol=5e-4,
            posture_reference=q0,
            target_weights=np.where(touch, 1.0, 0.0),
        )
        out = res.q[:, self.ik.action_order]
        err = np.where(touch, res.tip_error, 0.0).max(axis=1)
        return Projection(out, touch, err)
