"""Fingertip tactile pads: a visuo-tactile marker field computed from MuJoCo's contacts.

Each fingertip carries a pad: a site whose frame has x toward the fingertip, z out of the pad and
its origin on the pad surface, and a grid of markers on that surface (33 for the shipped hands,
see :class:`stages.sim.hand_spec.PadSpec`). Every call of :meth:`TactilePads.field` returns
``V`` of shape (F, M, 4) (F fingers, M markers), per marker:

* ``V[..., 0]`` depth [m], the normal-force proxy: how far the marker lies inside the touching
  surface. Each contact c of a fingertip geom gives a local plane of the other surface, through
  the other geom's surface point ``s_c = pos_c +- dist_c / 2 * n_c`` with normal ``u_c`` pointing
  out of that surface toward the pad. Marker i at world position ``w_i`` gets
  ``depth_i = max_c max(0, (s_c - w_i) . u_c)`` over the contacts whose point lies within
  ``contact_radius`` of the marker along the plane. Exact for flat surfaces; for curved ones it
  is the first-order (tangent-plane) estimate. It is 0 without contact and grows with the
  penetration MuJoCo's soft contacts allow, i.e. monotonically with the pressing force.
* ``V[..., 1:3]`` shear [m], in pad x and y: the tangential displacement, relative to the
  marker, of the surface point that touched it at contact onset (what a camera inside a
  GelSight-like pad sees as marker motion). The touch point is stored in the touching body's
  frame; when the displacement exceeds ``max_shear`` the pad slips and the anchor is dragged
  along, so the shear saturates while sliding. Shear therefore needs ``field`` to be called
  every step (or every control step) of an episode, and :meth:`TactilePads.reset` at its start.
* ``V[..., 3]`` contact flag (1.0 where depth > 0).

:meth:`TactilePads.finger_forces` gives per finger the total contact normal force [N] that the
constraint solver applied to the fingertip geoms (not a proxy).
"""

from __future__ import annotations

import mujoco
import numpy as np

from stages.sim.scene import Scene

__all__ = ["TactilePads"]


def _rotate_t(rot: np.ndarray, vec: np.ndarray) -> np.ndarray:
    """``rot[n].T @ vec[n]`` for stacks of rotations (N, 3, 3) and vectors (N, 3)."""
    return (rot * vec[:, :, None]).sum(axis=1)


class TactilePads:
    """The tactile pads of a scene's hand.

    Args:
        scene: the scene (gives the model, fingertip bodies, pad sites and pad geometry).
    """

    def __init__(self, scene: Scene):
        if not isinstance(scene, Scene):
            raise TypeError(f"TactilePads needs a stages.sim.scene.Scene, got {type(scene)}")
        model = scene.model
        self.model = model
        self.pad = scene.hand.pad
        self.n_fingers = len(scene.tip_body_ids)
        self.markers = self.pad.marker_positions()  # (M, 3) in the pad frame
        self._markers_t = np.ascontiguousarray(self.markers.T)  # (3, M)
        self.n_markers = len(self.markers)
        self.site_ids = np.asarray(scene.pad_site_ids)
        # geom -> finger index, for every geom on a fingertip body
        self.geom_finger = np.full(model.ngeom, -1, dtype=np.int64)
        for f, body in enumerate(scene.tip_body_ids):
            self.geom_finger[model.geom_bodyid == body] = f
        self._radius2 = float(self.pad.contact_radius) ** 2
        self._max_shear = float(self.pad.max_shear)
        self._fingers = np.arange(self.n_fingers)
        self.reset()

    @property
    def shape(self) -> tuple[int, int, int]:
        """Shape of the tactile field: (fingers, markers, 4)."""
        return (self.n_fingers, self.n_markers, 4)

    def reset(self) -> None:
        """Forget every marker's touch point (call at the start of an episode)."""
        self._anchor_body = np.full((self.n_fingers, self.n_markers), -1, dtype=np.int64)
        self._anchor_local = np.zeros((self.n_fingers, self.n_markers, 3))

    def marker_world(self, data: mujoco.MjData) -> np.ndarray:
        """Marker positions in the world [m].

        Returns:
            (F, M, 3) array.
        """
        rot = data.site_xmat[self.site_ids].reshape(-1, 3, 3)  # (F, 3, 3)
        pos = data.site_xpos[self.site_ids]  # (F, 3)
        return pos[:, None, :] + (rot @ self._markers_t).transpose(0, 2, 1)

    def _pad_contacts(self, data: mujoco.MjData):
        """Contacts touching a fingertip, one entry per (contact, fingertip side).

        Returns:
            None without such contacts, else (contact index, sigma, finger, other geom), each
            (K,); sigma is +1 where the fingertip is the contact's geom1, -1 where it is geom2.
        """
        ncon = data.ncon
        if ncon == 0:
            return None
        geom = data.contact.geom[:ncon].ravel()  # (2 ncon,)
        fing = self.geom_finger[geom]
        sel = np.flatnonzero(fing >= 0)
        if sel.size == 0:
            return None
        return sel >> 1, 1.0 - 2.0 * (sel & 1), fing[sel], geom[sel ^ 1]

    def field(self, data: mujoco.MjData) -> np.ndarray:
        """Tactile field of the current contacts; updates the shear anchors.

        Args:
            data: data of the scene, after ``mj_step`` or ``mj_forward``.

        Returns:
            (F, M, 4) array: depth [m], shear x, shear y [m] in the pad frame, contact flag.
        """
        out = np.zeros((self.n_fingers, self.n_markers, 4))
        entries = self._pad_contacts(data)
        if entries is None:
            self._anchor_body.fill(-1)
            return out
        idx, sigma, finger, other = entries
        con = data.contact
        normal = con.frame[idx, :3]  # (K, 3), from geom1 to geom2
        surf = con.pos[idx] + (0.5 * sigma * con.dist[idx])[:, None] * normal  # (K, 3)
        sites = self.site_ids[finger]
        rot = data.site_xmat[sites].reshape(-1, 3, 3)  # (K, 3, 3) pad frames
        # in the pad frame: surface point -> pad origin, and the surface normal toward the pad
        origin = (rot * (data.site_xpos[sites] - surf)[:, :, None]).sum(axis=1)  # (K, 3)
        up = (rot * (normal * -sigma[:, None])[:, :, None]).sum(axis=1)  # (K, 3)
        rel = origin[:, None, :] + self.markers  # (K, M, 3) marker - surface point
        height = (rel @ up[:, :, None])[..., 0]  # (K, M), < 0 inside the surface
        reach = (rel * rel).sum(axis=2) - height * height <= self._radius2
        depth = np.where(reach, -height, 0.0)  # (K, M)
        if idx.size == 1:
            best = np.zeros((1, self.n_markers), dtype=np.int64)
            rows = finger
        else:  # best contact per (finger, marker)
            rows = np.unique(finger)
            depth = np.where(finger[None, :, None] == rows[:, None, None], depth, 0.0)
            best = depth.argmax(axis=1)  # (R, M)
            depth = np.take_along_axis(depth, best[:, None, :], axis=1)[:, 0, :]
        touching = depth > 0.0
        out[rows, :, 0] = np.where(touching, depth, 0.0)
        out[rows, :, 3] = touching
        body = np.full((self.n_fingers, self.n_markers), -1, dtype=np.int64)
        body[rows] = np.where(touching, self.model.geom_bodyid[other][best], -1)
        self._update_shear(data, body, out)
        return out

    def _update_shear(self, data, body, out) -> None:
        anchor_body, anchor_local = self._anchor_body, self._anchor_local
        touching = body >= 0
        if not touching.any():
            anchor_body.fill(-1)
            return
        world = self.marker_world(data)  # (F, M, 3)
        fresh = touching & (anchor_body != body)
        xpos, xmat = data.xpos, data.xmat.reshape(-1, 3, 3)
        if fresh.any():
            b = body[fresh]
            anchor_local[fresh] = _rotate_t(xmat[b], world[fresh] - xpos[b])
        anchor_body[:] = body
        b = body[touching]
        anchor = xpos[b] + (xmat[b] @ anchor_local[touching][:, :, None])[..., 0]  # (N, 3)
        rot = data.site_xmat[self.site_ids].reshape(-1, 3, 3)  # (F, 3, 3)
        finger_of = np.nonzero(touching)[0]
        frame = rot[finger_of]  # (N, 3, 3)
        disp = anchor - world[touching]  # (N, 3)
        shear = _rotate_t(frame, disp)[:, :2]  # (N, 2) pad x, y
        norm2 = (shear * shear).sum(axis=1)
        slip = norm2 > self._max_shear**2
        if slip.any():
            # drag the anchor along: keep its normal offset, clamp the tangential one
            shear[slip] *= (self._max_shear / np.sqrt(norm2[slip]))[:, None]
            fs = frame[slip]
            offset = (fs[:, :, :2] @ shear[slip][:, :, None])[..., 0]
            offset += fs[:, :, 2] * (disp[slip] * fs[:, :, 2]).sum(axis=1)[:, None]
            new = world[touching][slip] + offset
            sb = b[slip]
            flat = np.flatnonzero(touching.ravel())[slip]
            anchor_local.reshape(-1, 3)[flat] = _rotate_t(xmat[sb], new - xpos[sb])
        out[touching, 1:3] = shear

    def finger_forces(self, data: mujoco.MjData) -> np.ndarray:
        """Total contact normal force on each fingertip [N].

        Returns:
            (F,) array.
        """
        forces = np.zeros(self.n_fingers)
        entries = self._pad_contacts(data)
        if entries is None:
            return forces
        idx, _, finger, _ = entries
        con = data.contact
        adr = con.efc_address[idx]
        dim = con.dim[idx]
        valid = adr >= 0
        if not valid.any():
            return forces
        efc = data.efc_force
        if self.model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC:
            fn = np.where(valid, efc[np.maximum(adr, 0)], 0.0)
        else:  # pyramidal: the normal force is the sum over the 2 (dim - 1) pyramid edges
            rows = np.where(dim > 1, 2 * (dim - 1), 1)
            csum = np.concatenate(([0.0], np.cumsum(efc[: data.nefc])))
            start = np.maximum(adr, 0)
            fn = np.where(valid, csum[start + rows] - csum[start], 0.0)
        return np.bincount(finger, weights=fn, minlength=self.n_fingers)
