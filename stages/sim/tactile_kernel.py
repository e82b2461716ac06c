"""Compiled (numba) kernel of the tactile field of :mod:`stages.sim.tactile`.

One call does the whole field for one step, loops over (finger, marker, contact) in machine code,
and reads MuJoCo's arrays in place (the contact arrays are strided views into ``mjContact``), so
its cost is a few microseconds of argument passing plus the arithmetic. The definition is the one
documented in :mod:`stages.sim.tactile`, written contact by contact as in the reference test.

Arguments come in the order in which they change (per scene, per MjData, per step), so that
callers can bind the leading ones once with :func:`functools.partial`.

The kernel is compiled when this module is imported, for one explicit signature (any array
layout, so contiguous and strided inputs share it and nothing recompiles during an episode).
With numba's on-disk cache the compiled code is reused by later processes; where no cache
directory is writable it is compiled in memory instead (about a second per process).
"""

from __future__ import annotations

import numba
import numpy as np
from numba import types

__all__ = ["tactile_field_kernel"]

_F64_1 = types.Array(types.float64, 1, "A")
_F64_2 = types.Array(types.float64, 2, "A")
_I64_1 = types.Array(types.int64, 1, "A")
_SIGNATURE = types.void(
    _I64_1,  # pad site ids (F,)
    _F64_2,  # marker x, y in the pad frame (M, 2)
    _I64_1,  # geom -> finger, -1 off the fingertips (ngeom,)
    _I64_1,  # geom -> body (ngeom,)
    types.float64,  # contact_radius^2 [m^2]
    types.float64,  # max_shear [m]
    _I64_1,  # anchor body per flat (finger, marker), -1 for none (F M,)
    _F64_2,  # anchor point in the anchor body's frame (F M, 3)
    _F64_2,  # site_xpos (nsite, 3)
    _F64_2,  # site_xmat (nsite, 9)
    _F64_2,  # body xpos (nbody, 3)
    _F64_2,  # body xmat (nbody, 9)
    types.Array(types.int32, 2, "A"),  # contact geom (ncon, 2)
    _F64_2,  # contact pos (ncon, 3)
    _F64_2,  # contact frame (ncon, 9)
    _F64_1,  # contact dist (ncon,)
    types.Array(types.float64, 3, "A"),  # out (F, M, 4), zero on entry
)


@numba.njit(inline="always")
def _mul(mat, row, x, y, z):
    """``R @ (x, y, z)`` for the row-major 3x3 rotation ``mat[row]`` (a (n, 9) array)."""
    return (
        mat[row, 0] * x + mat[row, 1] * y + mat[row, 2] * z,
        mat[row, 3] * x + mat[row, 4] * y + mat[row, 5] * z,
        mat[row, 6] * x + mat[row, 7] * y + mat[row, 8] * z,
    )


@numba.njit(inline="always")
def _mul_t(mat, row, x, y, z):
    """``R.T @ (x, y, z)`` for the row-major 3x3 rotation ``mat[row]`` (a (n, 9) array)."""
    return (
        mat[row, 0] * x + mat[row, 3] * y + mat[row, 6] * z,
        mat[row, 1] * x + mat[row, 4] * y + mat[row, 7] * z,
        mat[row, 2] * x + mat[row, 5] * y + mat[row, 8] * z,
    )


def _field(
    site_ids,
    markers_xy,
    geom_finger,
    geom_body,
    radius2,
    max_shear,
    anchor_body,
    anchor_local,
    site_xpos,
    site_xmat,
    xpos,
    xmat,
    geom,
    pos,
    frame,
    dist,
    out,
):
    """Fill ``out`` with the tactile field and move the shear anchors (see the module docs)."""
    n_fingers, n_markers = out.shape[0], out.shape[1]
    ncon = geom.shape[0]
    # fingertip contact entries grouped by finger, each group in (contact, side) order (so the
    # first of equally deep contacts wins, as in the reference): the touched body, the other
    # geom's surface point and its outward normal (toward the pad)
    start = np.zeros(n_fingers + 1, np.int64)
    for c in range(ncon):
        for side in range(2):
            f = geom_finger[geom[c, side]]
            if f >= 0:
                start[f + 1] += 1
    for f in range(n_fingers):
        start[f + 1] += start[f]
    fill = start[:n_fingers].copy()
    entry_body = np.empty(start[n_fingers], np.int64)
    entry = np.empty((start[n_fingers], 6))  # surface point (3), outward normal (3)
    for c in range(ncon):
        for side in range(2):
            f = geom_finger[geom[c, side]]
            if f < 0:
                continue
            e = fill[f]
            fill[f] += 1
            sign = -1.0 if side == 0 else 1.0  # frame[:3] points from geom1 to geom2
            half = 0.5 * dist[c]
            for k in range(3):
                up = sign * frame[c, k]
                entry[e, k] = pos[c, k] - half * up
                entry[e, 3 + k] = up
            entry_body[e] = geom_body[geom[c, 1 - side]]
    for f in range(n_fingers):
        site = site_ids[f]
        ox, oy, oz = site_xpos[site, 0], site_xpos[site, 1], site_xpos[site, 2]
        for i in range(n_markers):
            flat = f * n_markers + i
            # marker in the world; markers have z = 0 in the pad frame
            mx, my = markers_xy[i, 0], markers_xy[i, 1]
            wx = ox + site_xmat[site, 0] * mx + site_xmat[site, 1] * my
            wy = oy + site_xmat[site, 3] * mx + site_xmat[site, 4] * my
            wz = oz + site_xmat[site, 6] * mx + site_xmat[site, 7] * my
            best, b = 0.0, -1
            for e in range(start[f], start[f + 1]):
                dx, dy, dz = wx - entry[e, 0], wy - entry[e, 1], wz - entry[e, 2]
                height = dx * entry[e, 3] + dy * entry[e, 4] + dz * entry[e, 5]
                if dx * dx + dy * dy + dz * dz - height * height <= radius2 and -height > best:
                    best, b = -height, entry_body[e]
            if b < 0:
                anchor_body[flat] = -1
                continue
            out[f, i, 0] = best
            out[f, i, 3] = 1.0
            bx, by, bz = xpos[b, 0], xpos[b, 1], xpos[b, 2]
            if anchor_body[flat] != b:  # fresh touch: anchor the touched point, in b's frame
                lx, ly, lz = _mul_t(xmat, b, wx - bx, wy - by, wz - bz)
                anchor_local[flat, 0], anchor_local[flat, 1], anchor_local[flat, 2] = lx, ly, lz
                anchor_body[flat] = b
            tx, ty, tz = _mul(
                xmat, b, anchor_local[flat, 0], anchor_local[flat, 1], anchor_local[flat, 2]
            )
            # touch point - marker, in the pad frame
            px, py, pz = _mul_t(site_xmat, site, bx + tx - wx, by + ty - wy, bz + tz - wz)
            norm = np.hypot(px, py)
            if norm > max_shear:  # slip: drag the anchor along, keep its normal offset
                scale = max_shear / norm
                px *= scale
                py *= scale
                tx, ty, tz = _mul(site_xmat, site, px, py, pz)
                lx, ly, lz = _mul_t(xmat, b, wx + tx - bx, wy + ty - by, wz + tz - bz)
                anchor_local[flat, 0], anchor_local[flat, 1], anchor_local[flat, 2] = lx, ly, lz
            out[f, i, 1] = px
            out[f, i, 2] = py


def _compile(cache: bool):
    return numba.njit(_SIGNATURE, cache=cache, nogil=True, error_model="numpy")(_field)


try:
    tactile_field_kernel = _compile(cache=True)
except RuntimeError:  # no writable cache location ("cannot cache function ..."): compile in memory
    tactile_field_kernel = _compile(cache=False)
