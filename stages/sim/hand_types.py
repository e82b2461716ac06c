"""Hand spec data types: fingers, tactile pad geometry and the validated hand description.

:mod:`stages.sim.hand_spec` loads and validates these from a hand's YAML; the types live here so
the loader (name lookups, error messages) and the description (action layout, masks) stay
separately readable.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pipeline.schema import Validated, param

__all__ = [
    "HAND_ROOT",
    "MOUNT_WRIST_JOINTS",
    "FingerSpec",
    "HandSpec",
    "HandSpecError",
    "PadSpec",
]

HAND_ROOT = Path(__file__).resolve().parents[2] / "assets" / "hands"
"""Directory that holds one folder per shipped hand."""

MOUNT_WRIST_JOINTS = ("wrist_tx", "wrist_ty", "wrist_tz", "wrist_rx", "wrist_ry", "wrist_rz")
"""Joint names of the actuated 6-DoF wrist the scene builder adds to a hand without one."""


class HandSpecError(ValueError):
    """A hand spec that is malformed or does not match its MJCF."""


@dataclass(frozen=True)
class FingerSpec:
    """One finger of a hand.

    Attributes:
        name: short finger name ("ff", "mf", "rf", "lf", "th").
        joints: the finger's joints, proximal to distal.
        tip_body: the distal body that carries the tactile pad.
        pad_site: site on ``tip_body`` whose frame is the pad frame (x toward the tip, z out of
            the pad, origin at the pad centre on its surface).
        actuators: the actuators that drive this finger, in action order.
    """

    name: str
    joints: tuple[str, ...]
    tip_body: str
    pad_site: str
    actuators: tuple[str, ...]


@dataclass(frozen=True)
class PadSpec(Validated, section="pad", error=HandSpecError):
    """Geometry of one tactile pad (the same for every finger): a hand.yaml's ``pad``."""

    half_size: tuple[float, float] = param(
        (0.0085, 0.0058),
        "Half extents of the marker grid along pad x (finger axis) and y [m].",
        range=(0.0, None),
    )
    row_counts: tuple[int, ...] = param(
        (6, 5, 6, 5, 6, 5),
        "Markers per row; rows are spaced evenly along pad x and rows shorter than the longest "
        "are centred (a hexagonal grid). Their sum is the marker count.",
        range=(1, None),
    )
    contact_radius: float = param(
        0.012, "A contact influences markers within this tangential distance [m].", range=(0, None)
    )
    max_shear: float = param(
        0.002, "Marker displacement at which the pad slips and re-anchors [m].", range=(0, None)
    )

    def check(self) -> None:
        if min(self.half_size) <= 0 or self.contact_radius <= 0 or self.max_shear <= 0:
            raise HandSpecError("pad sizes, contact_radius and max_shear must be > 0")
        if not self.row_counts:
            raise HandSpecError("pad.row_counts must list at least one row")

    @property
    def n_markers(self) -> int:
        """Markers per pad."""
        return int(sum(self.row_counts))

    def marker_positions(self) -> np.ndarray:
        """Marker positions in the pad frame [m].

        Returns:
            (n_markers, 3) array with z = 0 (markers lie on the pad surface).
        """
        rows = len(self.row_counts)
        kmax = max(self.row_counts)
        hx, hy = self.half_size
        xs = np.linspace(-hx, hx, rows) if rows > 1 else np.zeros(1)
        out = []
        for x, k in zip(xs, self.row_counts, strict=True):
            half = hy * (k - 1) / (kmax - 1) if kmax > 1 else 0.0
            for y in np.linspace(-half, half, k):
                out.append((x, y, 0.0))
        return np.asarray(out, dtype=np.float64)  # (n_markers, 3)


@dataclass(frozen=True)
class HandSpec:
    """A validated hand description.

    Attributes:
        name: hand name (folder name under ``assets/hands``).
        mjcf: absolute path of the hand MJCF.
        side: "right" or "left".
        root_body: the hand's outermost body (attached to the scene's wrist mount when
            ``wrist_joints`` is empty).
        palm_body: the palm body.
        fingers: fingers in tactile-field and action order.
        wrist_joints: the 6 wrist joints (tx, ty, tz, rx, ry, rz), or () when the MJCF has none.
        wrist_actuators: actuators of the wrist joints, or () when the MJCF has none.
        mount_pos: position of ``root_body`` in the mounted wrist frame [m] (wrist-less hands).
            That frame is the hand's palm-down frame at zero action: its x is world y, its y
            world z, its z world x (the direction the fingers point).
        mount_quat: orientation (w, x, y, z) of ``root_body`` in the mounted wrist frame.
        mount_strip: the bodies from ``root_body`` down to the spec's ``mount.body``, then that
            body: the scene strips all of joints, and all but the last of geoms and mass
            (:mod:`stages.sim.hand_mount`); () when the hand is mounted at its root body.
        open_pose: finger joint -> angle [rad]; joints not listed are 0.
        neutral_pose: finger joint -> angle [rad]; joints not listed are 0.
        pad: tactile pad geometry.
        joint_ranges: finger joint -> (low, high) [rad] read from the MJCF.
        coupling: per finger actuator (``finger_actuators`` order), the (index into
            ``finger_joints``, coefficient) pairs whose weighted sum is its target: a joint
            actuator drives one joint with coefficient 1, a fixed-tendon actuator (Menagerie's
            Shadow Hand couples J1 + J2 of four fingers) the tendon's joints with its coefficients.
        thumb: name of the thumb, any finger ("" on construction: the last finger).
        added_sites: (site, body, pos, quat) of the pad sites the spec adds to its MJCF.
        gain_scale: (kp, force limit) factors on the finger actuators (the spec's ``control``).
        seeds: IK seed layout name -> {"height" | "azimuth" | "standoff": per-finger values in
            finger order}: the spec's overrides of where its pads go (``seeds`` in the hand.yaml).
    """

    name: str
    mjcf: Path
    side: str
    root_body: str
    palm_body: str
    fingers: tuple[FingerSpec, ...]
    wrist_joints: tuple[str, ...]
    wrist_actuators: tuple[str, ...]
    mount_pos: tuple[float, float, float]
    mount_quat: tuple[float, float, float, float]
    open_pose: dict[str, float] = field(hash=False)
    neutral_pose: dict[str, float] = field(hash=False)
    pad: PadSpec
    joint_ranges: dict[str, tuple[float, float]] = field(hash=False)
    coupling: tuple[tuple[tuple[int, float], ...], ...] = ()
    thumb: str = ""
    added_sites: tuple = ()
    gain_scale: tuple[float, float] = (1.0, 1.0)
    seeds: dict[str, dict[str, tuple[float, ...]]] = field(default_factory=dict, hash=False)
    mount_strip: tuple[str, ...] = ()

    def __post_init__(self):
        if not self.thumb:
            object.__setattr__(self, "thumb", self.fingers[-1].name)
        if not self.coupling:  # no coupling given: one joint actuator per joint, in joint order
            identity = tuple(((j, 1.0),) for j in range(len(self.finger_joints)))
            object.__setattr__(self, "coupling", identity)
        identity = tuple(((j, 1.0),) for j in range(len(self.finger_joints)))
        object.__setattr__(self, "_direct", self.coupling == identity)

    @property
    def has_wrist(self) -> bool:
        """Whether the MJCF carries its own actuated 6-DoF wrist."""
        return bool(self.wrist_joints)

    @property
    def finger_names(self) -> tuple[str, ...]:
        """Finger names in order."""
        return tuple(f.name for f in self.fingers)

    @property
    def finger_joints(self) -> tuple[str, ...]:
        """All finger joints, finger by finger (the joint-space order of ``q``)."""
        return tuple(j for f in self.fingers for j in f.joints)

    @property
    def finger_actuators(self) -> tuple[str, ...]:
        """All finger actuators, finger by finger (the order of :meth:`finger_ctrl`'s output)."""
        return tuple(a for f in self.fingers for a in f.actuators)

    @property
    def actuators(self) -> tuple[str, ...]:
        """All actuator names in action order (wrist first); see :meth:`action_layout`."""
        wrist = self.wrist_actuators or tuple(f"A_{j}" for j in MOUNT_WRIST_JOINTS)
        return wrist + self.finger_actuators

    @property
    def n_action(self) -> int:
        """Length of the action vector: 6 wrist dimensions and one target per finger joint."""
        return 6 + len(self.finger_joints)

    def action_layout(self) -> tuple[str, ...]:
        """Names of the action dimensions: 3 wrist translations, 3 wrist rotations, then the
        finger joints (the action is joint space for every hand; :meth:`finger_ctrl` maps it
        onto the actuators)."""
        wrist = self.wrist_joints or MOUNT_WRIST_JOINTS
        return tuple(wrist) + self.finger_joints

    @property
    def direct(self) -> bool:
        """Whether every finger joint has its own joint actuator, in joint order (identity map)."""
        return self._direct

    def coupling_matrix(self) -> np.ndarray:
        """The joint -> actuator map as a matrix: ``ctrl = M @ q``.  # (A, J)"""
        m = np.zeros((len(self.coupling), len(self.finger_joints)))
        for a, terms in enumerate(self.coupling):
            for j, coef in terms:
                m[a, j] += coef
        return m

    def finger_ctrl(self, q: np.ndarray) -> np.ndarray:
        """Finger actuator targets that realise joint targets ``q`` (direct hands: ``q`` itself).

        Args:
            q: joint targets in :attr:`finger_joints` order [rad].  # (..., J)

        Returns:
            Actuator targets in :attr:`finger_actuators` order.  # (..., A)
        """
        q = np.asarray(q, dtype=np.float64)
        if self.direct:
            return q
        return q @ self.coupling_matrix().T

    def finger_q(self, ctrl: np.ndarray) -> np.ndarray:
        """Joint targets of actuator targets: the least-norm ``q`` with ``finger_ctrl(q) == ctrl``
        (a coupled tendon's target is shared out in proportion to its coefficients).

        Args:
            ctrl: actuator targets in :attr:`finger_actuators` order.  # (..., A)

        Returns:
            Joint targets [rad].  # (..., J)
        """
        ctrl = np.asarray(ctrl, dtype=np.float64)
        if self.direct:
            return ctrl
        return ctrl @ np.linalg.pinv(self.coupling_matrix()).T

    @property
    def thumb_index(self) -> int:
        """Index of the thumb (``thumb``, the spec names it) in finger order."""
        return self.finger_index(self.thumb)

    def finger_index(self, finger: str) -> int:
        """Index of a finger by name.

        Raises:
            HandSpecError: when the finger does not exist (lists the valid names).
        """
        try:
            return self.finger_names.index(finger)
        except ValueError:
            raise HandSpecError(
                f"hand {self.name!r} has no finger {finger!r}; fingers: {list(self.finger_names)}"
            ) from None

    def finger_joint_indices(self, finger: str) -> np.ndarray:
        """Indices of a finger's joints in :attr:`finger_joints` (the ``q`` joint order)."""
        i = self.finger_index(finger)
        start = sum(len(f.joints) for f in self.fingers[:i])
        return np.arange(start, start + len(self.fingers[i].joints))

    def finger_action_indices(self, finger: str) -> np.ndarray:
        """Indices of a finger's joint targets in the action vector."""
        return 6 + self.finger_joint_indices(finger)

    def finger_mask_to_action_mask(self, mask, wrist: bool = False) -> np.ndarray:
        """Expand a per-finger mask to a per-action-dimension mask.

        Args:
            mask: one bool per finger, in finger order.
            wrist: value for the 6 wrist dimensions.

        Returns:
            (n_action,) bool array.
        """
        mask = np.asarray(mask, dtype=bool).reshape(-1)
        if mask.shape != (len(self.fingers),):
            raise HandSpecError(
                f"finger mask has {mask.size} entries; hand {self.name!r} has "
                f"{len(self.fingers)} fingers {list(self.finger_names)}"
            )
        out = np.zeros(self.n_action, dtype=bool)
        out[:6] = wrist
        for f, on in zip(self.fingers, mask, strict=True):
            out[self.finger_action_indices(f.name)] = on
        return out

    def pose_vector(self, pose: str = "open") -> np.ndarray:
        """A named pose as joint angles in :attr:`finger_joints` order [rad].

        Args:
            pose: "open" or "neutral".
        """
        table = {"open": self.open_pose, "neutral": self.neutral_pose}
        if pose not in table:
            raise HandSpecError(f"unknown pose {pose!r}; poses: {sorted(table)}")
        values = table[pose]
        return np.array([values.get(j, 0.0) for j in self.finger_joints], dtype=np.float64)
