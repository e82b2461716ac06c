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

Two backends compute the same field: ``"numba"`` (default where numba is importable), one
compiled kernel in :mod:`stages.sim.tactile_kernel` that costs a few microseconds per call, and
``"numpy"``, vectorised array code whose per-call overhead (tens of array operations) dominates.
"""

from __future__ import annotations

import functools
import warnings

import mujoco
import numpy as np

from stages.sim.scene import Scene

__all__ = ["BACKENDS", "TactileError", "TactilePads", "default_backend"]

BACKENDS = ("numba", "numpy")
"""Valid ``backend`` arguments of :class:`TactilePads`."""


@functools.cache
def _numba_kernel():
    """The compiled field kernel, or the ImportError that keeps numba from giving it."""
    try:
        from stages.sim.tactile_kernel import tactile_field_kernel
    except ImportError as err:
        return err
    return tactile_field_kernel


def default_backend() -> str:
    """The backend :class:`TactilePads` uses unless told: "numba" where it imports, else "numpy".

    The first call imports numba and loads (or compiles) the kernel.
    """
    return "numpy" if isinstance(_numba_kernel(), ImportError) else "numba"


class TactileError(ValueError):
    """Invalid tactile pad arguments."""


def _require_numba_kernel():
    kernel = _numba_kernel()
    if isinstance(kernel, ImportError):
        raise TactileError(f"tactile backend 'numba' is unavailable ({kernel}); use 'numpy'")
    return kernel


_SIDE_SIGN = np.array([-1.0, 1.0])  # u = n * sign: the fingertip is geom1 (0) or geom2 (1)


def _rot_t(rot: np.ndarray, vec: np.ndarray) -> np.ndarray:
    """``rot[n].T @ vec[n]`` for stacks of rotations (N, 3, 3) and vectors (N, 3)."""
    return np.einsum("nji,nj->ni", rot, vec)


def _rot(rot: np.ndarray, vec: np.ndarray) -> np.ndarray:
    """``rot[n] @ vec[n]`` for stacks of rotations (N, 3, 3) and vectors (N, 3)."""
    return np.einsum("nij,nj->ni", rot, vec)


class TactilePads:
    """The tactile pads of a scene's hand.

    With the numpy backend, :meth:`field` works on all (finger, contact, marker) triples at once:
    a handful of array operations whose count does not grow with the number of contacts, and an
    early return when no fingertip touches anything. The numba backend runs one compiled loop.

    Args:
        scene: the scene (gives the model, fingertip bodies, pad sites and pad geometry).
        backend: "numba" (compiled kernel) or "numpy"; both give the same field. None picks
            :func:`default_backend` (numba where it imports, with a warning where it does not).
    """

    def __init__(self, scene: Scene, backend: str | None = None):
        if not isinstance(scene, Scene):
            raise TypeError(f"TactilePads needs a stages.sim.scene.Scene, got {type(scene)}")
        if backend is not None and backend not in BACKENDS:
            raise TactileError(f"tactile backend must be one of {BACKENDS}, got {backend!r}")
        self._kernel = None
        if backend is None:
            backend = default_backend()
            if backend != "numba":
                warnings.warn(
                    f"numba unavailable ({_numba_kernel()}): the tactile field uses the slower "
                    "numpy backend",
                    RuntimeWarning,
                    stacklevel=2,
                )
        if backend == "numba":
            self._kernel = _require_numba_kernel()
        self.backend = backend
        model = scene.model
        self.model = model
        self.pad = scene.hand.pad
        self.n_fingers = len(scene.tip_body_ids)
        self.markers = self.pad.marker_positions()  # (M, 3) in the pad frame
        if np.any(self.markers[:, 2] != 0.0):
            raise ValueError("pad markers must lie on the pad surface (z = 0 in the pad frame)")
        self._markers_xy = np.ascontiguousarray(self.markers[:, :2])  # (M, 2)
        self.n_markers = len(self.markers)
        self.site_ids = np.asarray(scene.pad_site_ids)
        # geom -> finger index, for every geom on a fingertip body; geom -> body
        self.geom_finger = np.full(model.ngeom, -1, dtype=np.int64)
        for f, body in enumerate(scene.tip_body_ids):
            self.geom_finger[model.geom_bodyid == body] = f
        self._geom_body = np.asarray(model.geom_bodyid, dtype=np.int64)
        self._radius2 = float(self.pad.contact_radius) ** 2
        self._max_shear = float(self.pad.max_shear)
        self._finger_col = np.arange(self.n_fingers)[:, None, None]  # (F, 1, 1)
        # finger of each flat (finger, marker) index
        self._marker_finger = np.repeat(np.arange(self.n_fingers), self.n_markers)  # (F M,)
        # marker_rows[(f, m)] picks x_m, y_m, 1 against the basis rows of finger f
        F, M = self.n_fingers, self.n_markers
        self._marker_rows = np.zeros((F * M, 3 * F))  # (F M, 3 F)
        for f in range(F):
            block = self._marker_rows[f * M : (f + 1) * M, 3 * f : 3 * f + 3]
            block[:, :2] = self._markers_xy
            block[:, 2] = 1.0
        self._basis = np.empty((F, 3, 3))
        self._aug = np.zeros((F * M, 5 + F))  # [w, |w|^2, 1, one-hot finger] per marker
        self._aug[:, 4] = 1.0
        self._aug[np.arange(F * M), 5 + self._marker_finger] = 1.0
        self._other_finger = 1.0 - np.eye(F)  # (F, F)
        self._flat_rows = np.arange(F * M)
        self._site_ids64 = self.site_ids.astype(np.int64)
        # shear anchors, flat (finger, marker): touched body (-1 for none), touch point in its frame
        self._anchor_body = np.full(F * M, -1, dtype=np.int64)  # (F M,)
        self._anchor_local = np.zeros((F * M, 3))  # (F M, 3)
        self._bound_data = None  # the MjData whose arrays self._call has bound
        self._call = None

    def _bind(self, data: mujoco.MjData) -> None:
        """Bind the kernel to this scene's constants, the anchors and ``data``'s arrays.

        MjData's arrays keep their memory for its lifetime, so the views stay valid; binding
        saves their lookups and the argument passing on every call.
        """
        self._bound_data = data
        self._call = functools.partial(
            self._kernel,
            self._site_ids64,
            self._markers_xy,
            self.geom_finger,
            self._geom_body,
            self._radius2,
            self._max_shear,
            self._anchor_body,
            self._anchor_local,
            data.site_xpos,
            data.site_xmat,
            data.xpos,
            data.xmat,
        )

    def __getstate__(self) -> dict:
        # the compiled kernel is process-local: pickles carry the backend name and reload it
        return {**self.__dict__, "_kernel": None, "_call": None, "_bound_data": None}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        if self.backend == "numba":
            self._kernel = _require_numba_kernel()

    @property
    def shape(self) -> tuple[int, int, int]:
        """Shape of the tactile field: (fingers, markers, 4)."""
        return (self.n_fingers, self.n_markers, 4)

    def reset(self) -> None:
        """Forget every marker's touch point (call at the start of an episode)."""
        self._anchor_body.fill(-1)
        self._anchor_local.fill(0.0)

    def marker_world(self, data: mujoco.MjData) -> np.ndarray:
        """Marker positions in the world [m].

        Returns:
            (F, M, 3) array.
        """
        return self._pad_frames(data)[1].reshape(self.n_fingers, self.n_markers, 3)

    def _pad_frames(self, data: mujoco.MjData):
        """Pad rotations (F, 3, 3) and marker world positions (F M, 3), flat (finger, marker)."""
        rot = data.site_xmat.take(self.site_ids, axis=0).reshape(-1, 3, 3)
        # rows: pad x axis, pad y axis and origin of each finger; markers have z = 0, so
        # w = x * (pad x axis) + y * (pad y axis) + origin, one matmul for all fingers
        basis = self._basis
        basis[:, :2] = rot.transpose(0, 2, 1)[:, :2]
        basis[:, 2] = data.site_xpos.take(self.site_ids, axis=0)
        return rot, self._marker_rows @ basis.reshape(-1, 3)

    def _pad_contacts(self, data: mujoco.MjData):
        """Contacts touching a fingertip, one entry per (contact, fingertip side).

        Returns:
            None without such contacts, else (contact index, side, finger, other geom), each
            (K,); side is 0 where the fingertip is the contact's geom1, 1 where it is geom2.
        """
        ncon = data.ncon
        if ncon == 0:
            return None
        geom = data.contact.geom[:ncon].ravel()  # (2 ncon,)
        fing = self.geom_finger.take(geom)
        sel = (fing >= 0).nonzero()[0]
        if sel.size == 0:
            return None
        return sel >> 1, sel & 1, fing[sel], geom[sel ^ 1]

    def field(self, data: mujoco.MjData) -> np.ndarray:
        """Tactile field of the current contacts; updates the shear anchors.

        Args:
            data: data of the scene, after ``mj_step`` or ``mj_forward``.

        Returns:
            (F, M, 4) array: depth [m], shear x, shear y [m] in the pad frame, contact flag.
        """
        F, M = self.n_fingers, self.n_markers
        out = np.zeros((F, M, 4))
        if self._kernel is not None:
            if data.ncon == 0:
                self._anchor_body.fill(-1)
                return out
            if data is not self._bound_data:
                self._bind(data)
            con = data.contact
            self._call(con.geom, con.pos, con.frame, con.dist, out)
            return out
        entries = self._pad_contacts(data)
        if entries is None:
            self._anchor_body.fill(-1)
            return out
        idx, side, finger, other = entries
        con = data.contact
        u = con.frame[idx, :3] * _SIDE_SIGN.take(side)[:, None]  # (K, 3) out of the other surface
        surf = con.pos[idx] - (0.5 * con.dist[idx])[:, None] * u  # (K, 3) its surface point
        rot, world = self._pad_frames(data)  # (F, 3, 3), (F M, 3)
        # every (marker, contact) pair in one matmul of augmented vectors:
        # [w, |w|^2, 1] . [-u, 0, s.u] = (s - w) . u = depth and
        # [w, |w|^2, 1] . [-2 s, 1, |s|^2] = |w - s|^2
        # every (marker, contact) pair in one matmul of augmented vectors:
        # [w, |w|^2, 1, e_f] . [-u, 0, s.u, 0] = (s - w) . u = depth and
        # [w, |w|^2, 1, e_f] . [-2 s, 1, |s|^2, 1 - e_k] = |w - s|^2 (+ 1 m^2 on other fingers)
        K = len(idx)
        coef = np.zeros((5 + F, 2 * K))
        coef[:3, :K] = -u.T
        coef[4, :K] = np.einsum("ij,ij->i", surf, u)
        coef[:3, K:] = -2.0 * surf.T
        coef[3, K:] = 1.0
        coef[4, K:] = np.einsum("ij,ij->i", surf, surf)
        coef[5:, K:] = self._other_finger.take(finger, axis=1)
        aug = self._aug
        aug[:, :3] = world
        aug[:, 3] = np.einsum("ij,ij->i", world, world)
        prod = aug @ coef  # (F M, 2K)
        depth = prod[:, :K]
        depth = depth * (prod[:, K:] - depth * depth <= self._radius2)  # within contact_radius
        best = depth.argmax(axis=1)  # (F M,) deepest contact per marker
        deepest = depth.ravel().take(best + K * self._flat_rows).reshape(F, M)
        touching = deepest > 0.0
        out[..., 0] = deepest * touching
        out[..., 3] = touching
        body = self._geom_body.take(other).take(best)  # (F M,)
        self._update_shear(data, rot, world, touching.ravel(), body, out.reshape(-1, 4))
        return out

    def _update_shear(self, data, rot, world, touching, body, out) -> None:
        """Shear of the touching markers (flat (finger, marker) arrays); moves the anchors."""
        anchor_body, anchor_local = self._anchor_body, self._anchor_local
        tid = np.flatnonzero(touching)
        if tid.size == 0:
            anchor_body.fill(-1)
            return
        b = body[tid]  # (n,) touched bodies
        fresh = anchor_body[tid] != b
        anchor_body.fill(-1)
        anchor_body[tid] = b
        xpos, xmat = (
            data.xpos.take(b, axis=0),
            data.xmat.take(b, axis=0).reshape(-1, 3, 3),
        )  # (n, 3), (n, 3, 3)
        w = world.take(tid, axis=0)  # (n, 3)
        if fresh.all():
            anchor_local[tid] = _rot_t(xmat, w - xpos)
        elif fresh.any():
            anchor_local[tid[fresh]] = _rot_t(xmat[fresh], w[fresh] - xpos[fresh])
        disp = xpos + _rot(xmat, anchor_local[tid]) - w  # (n, 3) touch point - marker
        frame = rot.take(self._marker_finger.take(tid), axis=0)  # (n, 3, 3) pad frames
        local = _rot_t(frame, disp)  # (n, 3) in the pad frame
        norm2 = np.einsum("ij,ij->i", local[:, :2], local[:, :2])
        slip = norm2 > self._max_shear**2
        if slip.any():
            # drag the anchor along: keep its normal offset, clamp the tangential one
            s = np.flatnonzero(slip)
            local[s, :2] *= (self._max_shear / np.sqrt(norm2[s]))[:, None]
            new = w[s] + _rot(frame[s], local[s])
            anchor_local[tid[s]] = _rot_t(xmat[s], new - xpos[s])
        out[tid, 1:3] = local[:, :2]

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
