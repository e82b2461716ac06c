"""Pinch fitting of the contact-building policy's placements onto the object's surface.

The contact policy is trained on few objects that are pinched (the scripted expert's caging
pinches), so on an object of another size its sample is a pinch *for that other size*: the
thumb on the near side, roughly where it belongs, the fingers short of the far side by the
difference in width, or the whole hand too low. Projecting each pad onto its nearest surface
point (:class:`~stages.relocation.placement.PadProjector`) cannot repair that: the fingers are
centimetres off, so they are left hovering and the placement touches with one pad.

This post-processing keeps what the sample chose, its wrist orientation, the side the thumb is
on and which fingers oppose it, and refits the pads with the geometry of the contacts stage's
grasp sampler (:func:`stages.sim.grasp_sites.site_targets`, the same recipe as its pinches):

1. the pinch: the thumb (the hand spec's, wherever it is listed) and the ``fingers`` other
   pads nearest to the surface;
2. the grasp site: the horizontal thumb direction ``a`` from those fingers' centroid to the
   thumb, centred on the object's bounding-box axis at the pads' mean height (kept in the
   object's upper band, where both walls are squeezable and the palm stays above it);
3. targets: the first surface points along rays at that height, the fingers side by side on
   the ``-a`` wall, the thumb on the ``+a`` wall opposite them, ``standoff`` outside the
   surface (as the contacts stage's pinches: the fingertips' links around the pad sites stay
   clear of the object, and the squeeze that follows closes the gap);
4. the hand moves rigidly (a turn about the vertical and a translation, the best fit of its
   pinch pads onto the targets: :func:`stages.sim.grasp_sites.fit_pose`), then the batched IK
   of the contacts/synthesize stages fits the pinch pads (the other fingers are free),
   regularised toward the moved sample with a lighter wrist weight than the pad projector's
   (``wrist_weight``: the wrist may travel the centimetres a size difference takes).

It uses only the object's geometry (the same surface the pad projector queries) and the hand's
kinematics, no configuration of the held-out object; it is part of the contact-building
method, not of the harness.
"""

from __future__ import annotations

import math

import numpy as np

from stages.ik import solve_batched
from stages.ik.hand import HandWeights, hand_ik_problem
from stages.relocation.geometry import rotate_sample
from stages.relocation.placement import PLACEMENT_WEIGHTS, PadProjector, Pinch
from stages.sim.grasp_sites import PINCH_STANDOFF, GraspSite, fit_pose, site_targets

__all__ = ["PinchFitter"]

_TOP_CLEAR = 0.008  # [m] the pinch height stays this far below the top (contacts' value)
_BAND = 0.03  # [m] and at most this far below that (the palm stays above the object)
_BASE_CLEAR = 0.013  # [m] and this far above the base


class PinchFitter:
    """Refits placements into a thumb-versus-fingers pinch of one object (module docstring).

    Args:
        projector: the object's pad projector (scene, surface, IK problem, rest pose).
        fingers: fingers opposing the thumb.
        standoff: distance of the pad targets outside the surface [m]
            (:data:`stages.sim.grasp_sites.PINCH_STANDOFF`).
        iterations: IK iterations.
        wrist_weight: IK regulariser weight of the wrist (the fingers keep the placement's
            ``finger_weight``, :data:`~stages.relocation.placement.PLACEMENT_WEIGHTS`).

    Attributes:
        thumb: the thumb's pad index (the projector's: the hand spec's ``thumb_index``).
        others: the other fingers' pad indices, in finger order.  # (F-1,)
    """

    def __init__(
        self,
        projector: PadProjector,
        fingers: int = 2,
        standoff: float = PINCH_STANDOFF,
        iterations: int = 80,
        wrist_weight: float = 0.005,
    ):
        n_f = len(projector.scene.pad_site_ids)
        if not 1 <= fingers < n_f or standoff < 0 or iterations < 1 or wrist_weight < 0:
            raise ValueError(
                f"need 1 <= fingers <= {n_f - 1}, standoff >= 0 [m], iterations >= 1, "
                f"wrist_weight >= 0; got {fingers}, {standoff}, {iterations}, {wrist_weight}"
            )
        self.proj, self.fingers, self.iterations = projector, fingers, iterations
        self.thumb, self.others = projector.thumb, projector.others  # the spec's thumb
        self.standoff = standoff
        weights = HandWeights(wrist_weight, PLACEMENT_WEIGHTS.finger_weight)
        self.ik = hand_ik_problem(projector.scene, weights)
        lo, hi = projector.surface.bbox
        self.lo, self.hi = np.asarray(lo, float), np.asarray(hi, float)
        top = self.hi[2] - min(_TOP_CLEAR, 0.25 * (self.hi[2] - self.lo[2]))
        base = self.lo[2] + min(_BASE_CLEAR, 0.5 * (self.hi[2] - self.lo[2]))
        self.band = (min(max(base, top - _BAND), top), top)

    def _local(self, world: np.ndarray) -> np.ndarray:
        return (world - self.proj.obj_pos) @ self.proj.obj_rot

    def _world(self, local: np.ndarray) -> np.ndarray:
        return local @ self.proj.obj_rot.T + self.proj.obj_pos

    def targets(self, hand: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """World pad targets (F, 3) [m] and the pinch mask (F,) of placement ``hand``, or None
        when its thumb and fingers do not define a horizontal pinch axis."""
        pads = self._local(self.proj.pads(hand))  # (F, 3) object frame
        dist = np.abs(self.proj.surface.nearest(pads, distmax=1.0).distance)
        thumb, others = self.thumb, self.others
        chosen = np.argsort(dist[others])[: self.fingers]  # into ``others``
        placed = np.zeros(len(others), dtype=bool)
        placed[chosen] = True
        a = pads[thumb] - pads[others][placed].mean(axis=0)
        a[2] = 0.0
        if np.linalg.norm(a) < 1e-6:
            return None
        a /= np.linalg.norm(a)
        across = np.array([-a[1], a[0], 0.0])
        centre = 0.5 * (self.lo + self.hi)
        centre[2] = np.clip(pads[np.r_[others[chosen], thumb], 2].mean(), *self.band)
        surf = self.proj.surface
        site = GraspSite(a, centre, surf.support(a), surf.support(-a), False, False)
        offsets = pads[others] @ across
        points, normals = site_targets(surf, site, across, offsets, placed)
        order = np.argsort(np.r_[others, thumb])  # site_targets lists the thumb last
        mask = np.r_[placed, True][order]
        local = (points + self.standoff * normals)[order]
        return self._world(local), mask

    def fit(self, hands: np.ndarray) -> np.ndarray:
        """Pinch-fitted placements of ``hands`` (B, 6 + J); a placement without a pinch axis
        is returned as it is.  # (B, 6 + J)"""
        hands = np.asarray(hands, dtype=np.float64)
        out = hands.copy()
        rows, starts, goals, weights = [], [], [], []
        for i, h in enumerate(hands):
            t = self.targets(h)
            if t is None:
                continue
            target, mask = t
            moved = self._align(h, self.proj.pads(h)[mask], target[mask])
            rows.append(i)
            starts.append(moved)
            goals.append(np.where(mask[:, None], target, self.proj.pads(moved)))
            weights.append(mask.astype(np.float64))
        if not rows:
            return out
        ik = self.ik
        q0 = np.stack(starts)[:, ik.qpos_order]
        res = solve_batched(
            ik.problem,
            q0.copy(),
            np.stack(goals),
            max_iters=self.iterations,
            tol=5e-4,
            posture_reference=q0,
            target_weights=np.stack(weights),
        )
        out[rows] = res.q[:, ik.action_order]
        return out

    def aim(self, hands: np.ndarray, direction: np.ndarray, flip: bool = False) -> np.ndarray:
        """``hands`` (B, 6 + J) turned about the object's vertical axis so that their pinch
        pushes along the planar ``direction`` (from the fingers toward the thumb, the way the
        carry of the demonstrations moves the object; ``flip``: the thumb pushes). A turned
        sample is a pinch at another azimuth of the object, which :meth:`fit` then fits to the
        surface there (exactly the same pinch on a body of revolution).  # (B, 6 + J)"""
        want = math.atan2(direction[1], direction[0]) + (math.pi if flip else 0.0)
        out = np.asarray(hands, dtype=np.float64).copy()
        hp = np.asarray(self.proj.scene.hand_pos, dtype=np.float64)
        empty = np.zeros((1, 3), np.float32)
        for i, h in enumerate(out):
            pads = self.proj.pads(h)
            dist = np.abs(self.proj.surface.nearest(self._local(pads), distmax=1.0).distance)
            near = self.others[np.argsort(dist[self.others])[: self.fingers]]
            push = pads[self.thumb, :2] - pads[near, :2].mean(axis=0)
            turn = want - math.atan2(push[1], push[0])
            turn = math.atan2(math.sin(turn), math.cos(turn))
            _, _, out[i] = rotate_sample(empty, np.zeros(3), h, turn, self.proj.obj_pos[:2], hp)
        return out

    def _align(self, hand: np.ndarray, pads: np.ndarray, target: np.ndarray) -> np.ndarray:
        """``hand`` moved rigidly (turn about the vertical + translation) so that its ``pads``
        best fit ``target`` (both world, (K, 3))."""
        rot, pos = fit_pose(pads, target)  # world -> world, z kept up: a turn about z
        yaw = math.atan2(rot[1, 0], rot[0, 0])
        centre = self.proj.obj_pos[:2]
        empty = np.zeros((1, 3), np.float32)
        hp = np.asarray(self.proj.scene.hand_pos, dtype=np.float64)
        _, _, out = rotate_sample(empty, np.zeros(3), hand, yaw, centre, hp)
        out = np.asarray(out, dtype=np.float64)
        c = np.append(centre, 0.0)
        out[:3] += pos + rot @ c - c  # x -> R x + pos, about the turn centre c
        return out

    def pinch_fingers(self, hand: np.ndarray, touch: float = 0.005) -> np.ndarray:
        """Fingers (thumb excluded, in :attr:`others` order) whose pads are within ``touch``
        [m] of the surface.  # (F-1,)"""
        pads = self._local(self.proj.pads(np.asarray(hand, dtype=np.float64)))
        return np.abs(self.proj.surface.nearest(pads, distmax=1.0).distance[self.others]) < touch

    def pinch(self, hand: np.ndarray) -> Pinch:
        """The kinematic pinch check of ``hand`` (:meth:`PadProjector.pinch`)."""
        return self.proj.pinch(hand)
