"""Acceptance of solved contact configurations, checked in MuJoCo.

A configuration (wrist, finger joints, object at rest) is set in the object scene and
``mj_fwdPosition`` computes every contact. It is rejected, with the first reason that applies:

- ``self_collision``: two hand geoms penetrate (the model filters parent-child pairs and lets
  links touch only fingertips, so any hand-hand contact is a real collision);
- ``table_penetration``: a hand geom is deeper than ``penetration_tolerance`` in the table/floor;
- ``pad_too_deep``: a contacting pad is deeper than ``pad_depth`` in the object;
- ``object_penetration``: any other hand geom is deeper than ``penetration_tolerance``;
- ``pad_off_surface``: a contacting pad is farther than ``pad_tolerance`` from the surface
  (signed distance pad box - hulls by ``mj_geomDistance``);
- ``contact_off_pad``: the surface point nearest the pad lies outside the pad's marker region;
- ``not_clear``: a non-contacting fingertip is closer than ``clearance`` to the object;
- ``not_side`` (push): a contact is on a face whose normal points up (``n_z > 0.7``);
- ``no_opposition`` (grasp): the thumb's contact normal does not oppose the fingers' mean normal.

Every accepted configuration also gets its force-closure quality (:meth:`Acceptor.quality`, the
Ferrari–Canny epsilon of :mod:`stages.contacts.quality` with MuJoCo's pad–object friction).
"""

from __future__ import annotations

from functools import cached_property
from typing import NamedTuple

import mujoco
import numpy as np

from stages.contacts.config import GRASP_MODES
from stages.contacts.filters import finger_models
from stages.contacts.quality import epsilon_quality
from stages.sim.scene import Scene
from stages.sim.surface import ObjectSurface, nearest_hulls

__all__ = ["REASONS", "Acceptor", "ContactInfo"]

REASONS = (
    "ik_failed",
    "self_collision",
    "table_penetration",
    "pad_too_deep",
    "object_penetration",
    "pad_off_surface",
    "contact_off_pad",
    "not_clear",
    "not_side",
    "no_opposition",
)
_SIDE_NZ = 0.7


class ContactInfo(NamedTuple):
    """Per-finger contact facts of one accepted configuration (object frame).

    Attributes:
        point: surface point nearest each pad [m].  # (F, 3)
        normal: outward normal there.  # (F, 3)
        distance: signed pad-surface distance [m] (negative: penetration).  # (F,)
        pad_uv: that point in the pad frame (x toward the tip, y) [m].  # (F, 2)
        depth: deepest penetration of any hand geom into object or table [m] (>= 0).
    """

    point: np.ndarray
    normal: np.ndarray
    distance: np.ndarray
    pad_uv: np.ndarray
    depth: float


class Acceptor:
    """MuJoCo acceptance checks of one object scene.

    Args:
        cfg: the contacts config (tolerances).
        scene: the object scene built by :func:`stages.sim.scene_config.scene_from_config`.
        surface: surface queries of the same object.
        reference: the reference path (same results, more work): :meth:`first_touch` and
            :meth:`blocked` query contacts with :meth:`set` (the full position stage) rather
            than :meth:`collide`, :meth:`pad_distance` queries every hull.
    """

    def __init__(self, cfg, scene: Scene, surface: ObjectSurface, reference: bool = False):
        self.cfg, self.scene, self.surface = cfg, scene, surface
        self.model = scene.model
        self.data = mujoco.MjData(self.model)
        self.reference = reference
        self._fromto = np.zeros(6)
        self._probe = mujoco.MjData(self.model)  # first_touch's collision queries
        self._rest_qpos = self.model.qpos0.copy()
        adr = scene.object_qpos_adr
        self._rest_qpos[adr : adr + 7] = scene.object_rest_pose

    @cached_property
    def _geoms(self):
        m, sc = self.model, self.scene
        root = int(m.body_rootid[sc.palm_body_id])
        hand = np.array([m.body_rootid[m.geom_bodyid[g]] == root for g in range(m.ngeom)])
        obj = m.geom_bodyid == sc.object_body_id
        hulls = np.flatnonzero(obj & ((m.geom_contype != 0) | (m.geom_conaffinity != 0)))
        pads, tips = [], []
        for f, body in enumerate(sc.tip_body_ids):
            geoms = np.flatnonzero(m.geom_bodyid == body)
            local = m.site_pos[sc.pad_site_ids[f]]
            pads.append(int(geoms[np.argmin(np.linalg.norm(m.geom_pos[geoms] - local, axis=1))]))
            tips.append(geoms)
        return hand, obj, hulls, np.array(pads), tips

    def set(self, wrist: np.ndarray, q: np.ndarray) -> mujoco.MjData:
        """Put a configuration (object at rest) into the scene data and run the collisions."""
        d, sc = self.data, self.scene
        mujoco.mj_resetData(self.model, d)
        d.qpos[sc.wrist_qpos_adr] = wrist
        d.qpos[sc.finger_qpos_adr] = q
        adr = sc.object_qpos_adr
        d.qpos[adr : adr + 7] = sc.object_rest_pose
        mujoco.mj_fwdPosition(self.model, d)
        return d

    def collide(self, wrist: np.ndarray, q: np.ndarray) -> mujoco.MjData:
        """The contacts of a configuration (object at rest), as :meth:`set` finds them, in a
        data of their own: only the kinematics and the collision detection (``mj_kinematics``,
        ``mj_collision``; ``mj_fwdPosition`` also runs the inertia, constraint and actuator
        stages, which no contact depends on). The contact list is bit for bit the one of
        :meth:`set` (tests/stages/contacts/test_acceptance.py)."""
        d, sc = self._probe, self.scene
        d.qpos[:] = self._rest_qpos
        d.qpos[sc.wrist_qpos_adr] = wrist
        d.qpos[sc.finger_qpos_adr] = q
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_collision(self.model, d)
        return d

    @cached_property
    def _finger_scenes(self) -> list[tuple[mujoco.MjModel, mujoco.MjData]] | None:
        """Per finger, a model that collides only that finger's geoms with the others
        (:func:`stages.contacts.filters.finger_models`) and its data."""
        models = finger_models(self.model, self._geom_finger, len(self.scene.hand.fingers))
        return None if models is None else [(m, mujoco.MjData(m)) for m in models]

    def collide_finger(self, finger: int, wrist: np.ndarray, q: np.ndarray) -> mujoco.MjData:
        """The contacts of one finger's geoms with any other geom, as :meth:`collide` finds
        them (its own geoms' contacts with each other left out); :meth:`collide`'s data where
        the per-finger models are not available."""
        scenes = self._finger_scenes
        if scenes is None:
            return self.collide(wrist, q)
        m, d = scenes[finger]
        sc = self.scene
        d.qpos[:] = self._rest_qpos
        d.qpos[sc.wrist_qpos_adr] = wrist
        d.qpos[sc.finger_qpos_adr] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        return d

    def blocked(self, wrist: np.ndarray, q: np.ndarray, object_depth: float = 0.005) -> bool:
        """Whether a start pose is plainly infeasible: any hand geom in the table, or a geom
        deeper than ``object_depth`` [m] in the object (the IK moves fingertips a few mm only).
        """
        d = self.set(wrist, q) if self.reference else self.collide(wrist, q)
        hand, obj, _, _, _ = self._geoms
        n = d.ncon
        geom, dist = d.contact.geom[:n], d.contact.dist[:n]
        h1 = hand[geom[:, 0]]
        other = np.where(h1, geom[:, 1], geom[:, 0])  # the geom that is not the hand's
        deep = np.where(obj[other], dist < -object_depth, dist < 0.0)
        return bool((deep & (h1 != hand[geom[:, 1]])).any())

    @cached_property
    def _geom_finger(self) -> np.ndarray:
        """Finger index of every geom (-1: not a finger geom).  # (ngeom,)"""
        m, spec = self.model, self.scene.hand
        body = np.full(m.nbody, -1)
        for i, finger in enumerate(spec.fingers):
            for joint in finger.joints:
                body[m.jnt_bodyid[m.joint(joint).id]] = i
        for b in range(1, m.nbody):  # bodies below a finger's joints
            if body[b] < 0 and body[m.body_parentid[b]] >= 0:
                body[b] = body[m.body_parentid[b]]
        return body[m.geom_bodyid]

    def first_touch(
        self, wrist: np.ndarray, q: np.ndarray, finger: int, closed: np.ndarray, steps: int = 24
    ) -> tuple[float, bool]:
        """Close one finger from ``q`` toward ``closed`` until it first touches the object.

        Args:
            wrist: wrist joint values.  # (6,)
            q: finger joints at the start of the closure [rad].  # (J,)
            finger: the finger's index.
            closed: finger joints at the end of the closure [rad] (only this finger's are
                used).  # (J,)
            steps: grid steps along the path before a bisection refines the touch.

        Returns:
            (t, on_tip): the path fraction of the last pose clear of the object (1.0 when the
            finger never touches) and whether the first touch is by its tip body (pad or
            distal link) rather than a link nearer the palm.
        """
        spec = self.scene.hand
        idx = spec.finger_joint_indices(spec.fingers[finger].name)
        _, obj, _, _, tips = self._geoms
        mine = self._geom_finger == finger
        tip = np.zeros(len(mine), dtype=bool)
        tip[tips[finger]] = True

        hand = self._geoms[0]

        def touch(t: float) -> int:
            """0: clear; 1: the tip body touches the object; 2: blocked (another link touches
            the object, or the finger hits the table or another finger)."""
            qq = q.copy()
            qq[idx] = q[idx] + t * (closed[idx] - q[idx])
            d = self.set(wrist, qq) if self.reference else self.collide_finger(finger, wrist, qq)
            n = d.ncon
            if n == 0:
                return 0
            geom, dist = d.contact.geom[:n], d.contact.dist[:n]
            m1, m2 = mine[geom[:, 0]], mine[geom[:, 1]]
            live = (dist < 0) & (m1 | m2)
            if not live.any():
                return 0
            own = np.where(m1, geom[:, 0], geom[:, 1])[live]
            other = np.where(m1, geom[:, 1], geom[:, 0])[live]
            on_obj = obj[other]
            if (on_obj & ~tip[own]).any():
                return 2
            # another body: the table, or another finger/the palm pressed in (not merely
            # touching); the finger's own geoms never count
            foreign = ~on_obj & ~(m1 & m2)[live]
            if (foreign & (~hand[other] | (dist[live] < -1e-5))).any():
                return 2
            return 1 if on_obj.any() else 0

        lo = 0.0
        for t in np.linspace(0.0, 1.0, steps + 1)[1:]:
            hit = touch(float(t))
            if hit:
                hi = float(t)
                for _ in range(4):
                    mid = 0.5 * (lo + hi)
                    if touch(mid):
                        hi = mid
                    else:
                        lo = mid
                return lo, hit == 1 and touch(hi) == 1
            lo = float(t)
        return 1.0, False

    @cached_property
    def friction(self) -> np.ndarray:
        """Sliding friction of each finger's pad on the object (MuJoCo's default pair rule:
        the larger of the two geoms' coefficients).  # (F,)"""
        _, _, hulls, pads, _ = self._geoms
        obj = float(self.model.geom_friction[hulls, 0].max())
        return np.maximum(self.model.geom_friction[pads, 0], obj)

    def quality(self, info: ContactInfo, contact: np.ndarray) -> float:
        """Force-closure quality of an accepted configuration's contacting pads (Ferrari–Canny
        epsilon about the object's centre of mass, torques per object radius; 0: not in force
        closure)."""
        s = self.surface
        return epsilon_quality(
            info.point[contact], info.normal[contact], self.friction[contact], s.com, s.radius
        )

    def pad_distance(self, finger: int, distmax: float = 0.05) -> tuple[float, np.ndarray]:
        """Signed distance of a finger's pad to the object and the nearest object point (world)."""
        _, _, hulls, pads, _ = self._geoms
        best, point = distmax, None
        m, d, pad = self.model, self.data, int(pads[finger])
        lower = np.linalg.norm(d.geom_xpos[hulls] - d.geom_xpos[pad], axis=1)
        lower -= m.geom_rbound[hulls] + m.geom_rbound[pad]
        if not self.reference:
            hulls = nearest_hulls(m, d, hulls, pad, lower, distmax, self._fromto)
        for h in hulls:
            dist = mujoco.mj_geomDistance(
                self.model, self.data, int(pads[finger]), int(h), distmax, self._fromto
            )
            if dist < best:
                best, point = dist, self._fromto[3:].copy()
        return float(best), point

    def on_pad(self, finger: int) -> bool:
        """Whether the finger's pad touches the object (within ``pad_tolerance``, at most
        ``pad_depth`` deep) at a point inside its pad region, as :meth:`check` asks of a
        contacting finger (after :meth:`set`).
        """
        dist, p = self.pad_distance(finger, distmax=0.05)
        if p is None or not -self.cfg.pad_depth <= dist <= self.cfg.pad_tolerance:
            return False
        d, site = self.data, self.scene.pad_site_ids[finger]
        rel = d.site_xmat[site].reshape(3, 3).T @ (p - d.site_xpos[site])
        hx, hy = self.scene.hand.pad.half_size
        return bool(abs(rel[0]) <= hx + 1e-3 and abs(rel[1]) <= hy + 1e-3)

    def check(
        self, mode: str, wrist: np.ndarray, q: np.ndarray, contact: np.ndarray, normals
    ) -> tuple[str | None, ContactInfo | None]:
        """Check one configuration.

        Args:
            mode: "push", "grasp" or "hold" (checked as a grasp).
            wrist: wrist joint values.  # (6,)
            q: finger joints [rad].  # (J,)
            contact: contacting fingers.  # (F,)
            normals: sampled target normals (world), a hint for the normal query.  # (F, 3)

        Returns:
            (reason, None) for a rejection, (None, info) for an acceptance.
        """
        d = self.set(wrist, q)
        worst, depth = self._collision(d, contact)
        if worst:
            return worst, None
        reason, pads = self._pad_contacts(d, contact, normals)
        if reason:
            return reason, None
        point, normal, dist_out, uv = pads
        if mode == "push" and np.any(normal[contact, 2] > _SIDE_NZ):
            return "not_side", None
        if mode in GRASP_MODES:
            thumb = self.scene.hand.thumb_index
            fingers = contact.copy()
            fingers[thumb] = False
            if not fingers.any():
                return "no_opposition", None
            mean = normal[fingers].mean(axis=0)
            mean /= max(np.linalg.norm(mean), 1e-9)
            if float(normal[thumb] @ mean) > self.cfg.opposition:
                return "no_opposition", None
        return None, ContactInfo(point, normal, dist_out, uv, depth)

    def _collision(self, d: mujoco.MjData, contact: np.ndarray) -> tuple[str | None, float]:
        """The hand contacts' worst collision reason (the earliest of :data:`REASONS`; None)
        and the deepest penetration of a non-contacting hand geom [m] (the contact arrays
        read once: a view per contact costs more than its classification)."""
        cfg = self.cfg
        hand, obj, _, pads, _ = self._geoms
        n = d.ncon
        if n == 0:
            return None, 0.0
        geom, dist = d.contact.geom[:n], d.contact.dist[:n]
        h1, h2 = hand[geom[:, 0]], hand[geom[:, 1]]
        mine = np.where(h1, geom[:, 0], geom[:, 1])
        other = np.where(h1, geom[:, 1], geom[:, 0])
        one = h1 != h2  # exactly one hand geom: against the object or the table/floor
        allowed = np.zeros(len(hand), dtype=bool)
        allowed[pads[contact]] = True
        on_obj = one & obj[other]
        pad = on_obj & allowed[mine]
        elsewhere = one & ~pad  # the table, or a non-contacting hand geom on the object
        deep = -dist
        found = (
            ("self_collision", h1 & h2 & (dist < -1e-5)),
            ("table_penetration", one & ~on_obj & (deep > cfg.penetration_tolerance)),
            ("pad_too_deep", pad & (deep > cfg.pad_depth)),
            ("object_penetration", on_obj & ~pad & (deep > cfg.penetration_tolerance)),
        )
        worst = next((reason for reason, hit in found if hit.any()), None)
        depth = max(0.0, float(deep[elsewhere].max())) if elsewhere.any() else 0.0
        return worst, depth

    def _pad_contacts(self, d: mujoco.MjData, contact: np.ndarray, normals):
        """(reason, None) for a pad off its contract, else (None, (points from the object's
        rest position, normals, pad distances, pad uv)).  # (F, 3), (F, 3), (F,), (F, 2)"""
        cfg, sc = self.cfg, self.scene
        n_f = len(contact)
        obj_pos = sc.object_rest_pose[:3]
        point, normal = np.zeros((n_f, 3)), np.zeros((n_f, 3))
        dist_out, uv = np.zeros(n_f), np.zeros((n_f, 2))
        hx, hy = sc.hand.pad.half_size
        for f in range(n_f):
            dist, p = self.pad_distance(f, distmax=0.05)
            dist_out[f] = dist
            if not contact[f]:
                if dist < cfg.clearance:
                    return "not_clear", None
                continue
            if dist > cfg.pad_tolerance or p is None:
                return "pad_off_surface", None
            site = sc.pad_site_ids[f]
            rel = d.site_xmat[site].reshape(3, 3).T @ (p - d.site_xpos[site])
            if abs(rel[0]) > hx + 1e-3 or abs(rel[1]) > hy + 1e-3:
                return "contact_off_pad", None
            uv[f] = rel[:2]
            point[f] = p - obj_pos
        # the contact normals in one query (each point's answer is its own: the same numbers)
        sel = np.asarray(contact, dtype=bool)
        hint = np.asarray(normals, dtype=np.float64)[sel]
        normal[sel] = self.surface.nearest(point[sel] + 0.005 * hint).normal
        return None, (point, normal, dist_out, uv)
