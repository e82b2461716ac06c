"""Hand spec: the one description of a hand that every simulating stage talks to.

A hand spec is a small YAML file beside an MJCF hand (``assets/hands/<name>/hand.yaml``). It names
the fingertip bodies and tactile pad sites, each finger's joints (and, optionally, actuators), the
wrist joints (or none: the scene builder then mounts the hand on an actuated 6-DoF wrist), open and
neutral poses and the pad's marker grid. :func:`load_hand_spec` validates it against the compiled
MJCF, so a misspelt body fails at load time with the list of valid names.

The action vector is ``a = (p, r, q)``: wrist translation (3) [m], wrist rotation (3) [rad], then
the finger actuator targets in finger order (22 joint targets for the Shadow-like hands).

Example:
    >>> spec = load_hand_spec("dexforge_right")
    >>> spec.n_action, spec.action_layout()[:3]
    (28, ('wrist_tx', 'wrist_ty', 'wrist_tz'))
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import yaml

__all__ = [
    "HAND_ROOT",
    "MOUNT_WRIST_JOINTS",
    "FingerSpec",
    "HandSpec",
    "HandSpecError",
    "PadSpec",
    "available_hands",
    "load_hand_spec",
]

HAND_ROOT = Path(__file__).resolve().parents[2] / "assets" / "hands"
"""Directory that holds one folder per shipped hand."""

MOUNT_WRIST_JOINTS = ("wrist_tx", "wrist_ty", "wrist_tz", "wrist_rx", "wrist_ry", "wrist_rz")
"""Joint names of the actuated 6-DoF wrist the scene builder adds to a hand without one."""

_TOP_KEYS = {"name", "mjcf", "side", "root_body", "palm_body", "wrist", "mount", "fingers", "poses"}
_TOP_KEYS |= {"pad"}
_FINGER_KEYS = {"name", "joints", "tip_body", "pad_site", "actuators"}
_PAD_KEYS = {"half_size", "row_counts", "contact_radius", "max_shear"}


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
class PadSpec:
    """Geometry of one tactile pad (the same for every finger).

    Attributes:
        half_size: half extents of the marker grid along pad x (finger axis) and y [m].
        row_counts: markers per row; rows are spaced evenly along pad x and rows shorter than
            the longest are centred (a hexagonal grid). Their sum is the marker count.
        contact_radius: a contact influences markers within this tangential distance [m].
        max_shear: marker displacement at which the pad slips and re-anchors [m].
    """

    half_size: tuple[float, float] = (0.0085, 0.0058)
    row_counts: tuple[int, ...] = (6, 5, 6, 5, 6, 5)
    contact_radius: float = 0.012
    max_shear: float = 0.002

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
        mount_quat: orientation (w, x, y, z) of ``root_body`` in the mounted wrist frame.
        open_pose: finger joint -> angle [rad]; joints not listed are 0.
        neutral_pose: finger joint -> angle [rad]; joints not listed are 0.
        pad: tactile pad geometry.
        joint_ranges: finger joint -> (low, high) [rad] read from the MJCF.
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
        """All finger actuators in action order."""
        return tuple(a for f in self.fingers for a in f.actuators)

    @property
    def actuators(self) -> tuple[str, ...]:
        """All actuator names in action order (wrist first); see :meth:`action_layout`."""
        wrist = self.wrist_actuators or tuple(f"A_{j}" for j in MOUNT_WRIST_JOINTS)
        return wrist + self.finger_actuators

    @property
    def n_action(self) -> int:
        """Length of the action vector."""
        return 6 + len(self.finger_actuators)

    def action_layout(self) -> tuple[str, ...]:
        """Names of the action dimensions: 3 wrist translations, 3 wrist rotations, fingers.

        Finger dimensions are named after the joint a joint actuator drives (``FFJ3``) or after
        the actuator itself when it drives a tendon.
        """
        wrist = self.wrist_joints or MOUNT_WRIST_JOINTS
        return tuple(wrist) + tuple(self._finger_action_names)

    @property
    def _finger_action_names(self) -> tuple[str, ...]:
        names = []
        for f in self.fingers:
            for act in f.actuators:
                # joint actuators are named A_<joint> in dexforge hands; fall back to the actuator
                joint = act[2:] if act.startswith("A_") and act[2:] in f.joints else act
                names.append(joint)
        return tuple(names)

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
        """Indices of a finger's actuators in the action vector."""
        i = self.finger_index(finger)
        start = 6 + sum(len(f.actuators) for f in self.fingers[:i])
        return np.arange(start, start + len(self.fingers[i].actuators))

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


def available_hands() -> list[str]:
    """Names of the hands shipped under ``assets/hands`` (folders with a hand.yaml)."""
    return sorted(p.parent.name for p in HAND_ROOT.glob("*/hand.yaml"))


def _resolve(path_or_name: str | Path) -> Path:
    p = Path(path_or_name)
    if p.suffix in (".yaml", ".yml"):
        if not p.is_file():
            raise HandSpecError(f"hand spec file {str(p)!r} does not exist")
        return p.resolve()
    if p.is_dir() and (p / "hand.yaml").is_file():
        return (p / "hand.yaml").resolve()
    candidate = HAND_ROOT / str(path_or_name) / "hand.yaml"
    if candidate.is_file():
        return candidate
    raise HandSpecError(
        f"no hand {str(path_or_name)!r}: give a hand.yaml path or one of {available_hands()}"
    )


def _names(model: mujoco.MjModel, objtype: mujoco.mjtObj, count: int) -> list[str]:
    return [mujoco.mj_id2name(model, objtype, i) or f"<unnamed {i}>" for i in range(count)]


class _Checker:
    """Looks names up in the compiled MJCF and raises errors that list the valid ones."""

    def __init__(self, model: mujoco.MjModel, where: str):
        self.model = model
        self.where = where

    def need(self, kind: str, name: str, key: str) -> int:
        objtype, count = {
            "body": (mujoco.mjtObj.mjOBJ_BODY, self.model.nbody),
            "joint": (mujoco.mjtObj.mjOBJ_JOINT, self.model.njnt),
            "site": (mujoco.mjtObj.mjOBJ_SITE, self.model.nsite),
            "actuator": (mujoco.mjtObj.mjOBJ_ACTUATOR, self.model.nu),
        }[kind]
        idx = mujoco.mj_name2id(self.model, objtype, str(name))
        if idx < 0:
            available = _names(self.model, objtype, count)
            if kind == "body":
                available = available[1:]  # drop "world"
            raise HandSpecError(
                f"{self.where}: {key} names {kind} {name!r}, which the MJCF does not have; "
                f"available {kind}s: {', '.join(available) or '(none)'}"
            )
        return idx

    def joint_actuator(self, joint: str, key: str) -> str:
        jid = self.need("joint", joint, key)
        m = self.model
        for a in range(m.nu):
            if m.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT and m.actuator_trnid[a, 0] == jid:
                return mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, a)
        available = ", ".join(_names(m, mujoco.mjtObj.mjOBJ_ACTUATOR, m.nu)) or "(none)"
        raise HandSpecError(
            f"{self.where}: {key}: joint {joint!r} has no joint actuator; list the finger's "
            f"actuators explicitly (available actuators: {available})"
        )


def _check_keys(data: Any, allowed: set[str], where: str) -> dict:
    if not isinstance(data, dict):
        raise HandSpecError(f"{where}: expected a mapping, got {type(data).__name__}")
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise HandSpecError(f"{where}: unknown key(s) {unknown}; valid keys: {sorted(allowed)}")
    return data


def _floats(value: Any, n: int, key: str, where: str) -> tuple[float, ...]:
    arr = np.asarray(value, dtype=np.float64).reshape(-1)
    if arr.size != n or not np.all(np.isfinite(arr)):
        raise HandSpecError(f"{where}: {key} must be {n} finite numbers, got {value!r}")
    return tuple(float(v) for v in arr)


def _pad(data: Any, where: str) -> PadSpec:
    data = _check_keys(data or {}, _PAD_KEYS, f"{where}: pad")
    pad = PadSpec(
        half_size=_floats(data.get("half_size", PadSpec.half_size), 2, "pad.half_size", where),
        row_counts=tuple(int(k) for k in data.get("row_counts", PadSpec.row_counts)),
        contact_radius=float(data.get("contact_radius", PadSpec.contact_radius)),
        max_shear=float(data.get("max_shear", PadSpec.max_shear)),
    )
    if min(pad.half_size) <= 0 or pad.contact_radius <= 0 or pad.max_shear <= 0:
        raise HandSpecError(f"{where}: pad sizes, contact_radius and max_shear must be > 0")
    if not pad.row_counts or min(pad.row_counts) < 1:
        raise HandSpecError(f"{where}: pad.row_counts must be positive integers")
    return pad


def load_hand_spec(path_or_name: str | Path) -> HandSpec:
    """Load and validate a hand spec.

    Args:
        path_or_name: a shipped hand's name ("dexforge_right"), a hand folder, or a YAML path.

    Returns:
        The validated spec.

    Raises:
        HandSpecError: for unknown keys, a missing MJCF, or names (bodies, joints, sites,
            actuators) that the compiled MJCF does not have; the message lists the valid ones.
    """
    path = _resolve(path_or_name)
    where = f"hand spec {str(path)!r}"
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise HandSpecError(f"{where}: invalid YAML ({exc})") from None
    raw = _check_keys(raw, _TOP_KEYS, where)
    for key in ("name", "mjcf", "fingers", "root_body", "palm_body"):
        if key not in raw:
            raise HandSpecError(f"{where}: missing required key {key!r}")
    mjcf = (path.parent / raw["mjcf"]).resolve()
    if not mjcf.is_file():
        raise HandSpecError(f"{where}: mjcf file {str(mjcf)!r} does not exist")
    try:
        model = mujoco.MjModel.from_xml_path(str(mjcf))
    except ValueError as exc:
        raise HandSpecError(f"{where}: MJCF does not compile: {exc}") from None
    check = _Checker(model, where)
    side = str(raw.get("side", "right"))
    if side not in ("right", "left"):
        raise HandSpecError(f"{where}: side must be 'right' or 'left', got {side!r}")
    check.need("body", raw["root_body"], "root_body")
    check.need("body", raw["palm_body"], "palm_body")

    wrist = _check_keys(raw.get("wrist") or {}, {"joints", "actuators"}, f"{where}: wrist")
    wrist_joints = tuple(str(j) for j in wrist.get("joints", ()))
    if wrist_joints and len(wrist_joints) != 6:
        raise HandSpecError(
            f"{where}: wrist.joints must list 6 joints (tx, ty, tz, rx, ry, rz) or none, "
            f"got {len(wrist_joints)}"
        )
    wrist_acts = tuple(str(a) for a in wrist.get("actuators", ()))
    if wrist_joints and not wrist_acts:
        wrist_acts = tuple(check.joint_actuator(j, "wrist.joints") for j in wrist_joints)
    for a in wrist_acts:
        check.need("actuator", a, "wrist.actuators")

    fingers = []
    if not isinstance(raw["fingers"], list) or not raw["fingers"]:
        raise HandSpecError(f"{where}: fingers must be a non-empty list")
    for i, fraw in enumerate(raw["fingers"]):
        fw = f"{where}: fingers[{i}]"
        fraw = _check_keys(fraw, _FINGER_KEYS, fw)
        for key in ("name", "joints", "tip_body", "pad_site"):
            if key not in fraw:
                raise HandSpecError(f"{fw}: missing required key {key!r}")
        joints = tuple(str(j) for j in fraw["joints"])
        for j in joints:
            check.need("joint", j, f"fingers[{i}].joints")
        tip = check.need("body", fraw["tip_body"], f"fingers[{i}].tip_body")
        site = check.need("site", fraw["pad_site"], f"fingers[{i}].pad_site")
        if model.site_bodyid[site] != tip:
            raise HandSpecError(
                f"{fw}: pad_site {fraw['pad_site']!r} is not on tip_body {fraw['tip_body']!r}"
            )
        acts = fraw.get("actuators")
        if acts is None:
            acts = [check.joint_actuator(j, f"fingers[{i}].joints") for j in joints]
        for a in acts:
            check.need("actuator", a, f"fingers[{i}].actuators")
        fingers.append(
            FingerSpec(
                str(fraw["name"]),
                joints,
                str(fraw["tip_body"]),
                str(fraw["pad_site"]),
                tuple(str(a) for a in acts),
            )
        )
    names = [f.name for f in fingers]
    if len(set(names)) != len(names):
        raise HandSpecError(f"{where}: finger names must be unique, got {names}")
    all_joints = [j for f in fingers for j in f.joints]
    if len(set(all_joints)) != len(all_joints):
        raise HandSpecError(f"{where}: a joint is listed under two fingers: {all_joints}")

    ranges = {}
    for j in all_joints:
        jid = check.need("joint", j, "fingers")
        lo, hi = model.jnt_range[jid] if model.jnt_limited[jid] else (-np.pi, np.pi)
        ranges[j] = (float(lo), float(hi))
    poses = _check_keys(raw.get("poses") or {}, {"open", "neutral"}, f"{where}: poses")
    pose_tables = {}
    for pname in ("open", "neutral"):
        table = _check_keys(poses.get(pname) or {}, set(all_joints), f"{where}: poses.{pname}")
        values = {str(k): float(v) for k, v in table.items()}
        for j, v in values.items():
            lo, hi = ranges[j]
            if not lo - 1e-9 <= v <= hi + 1e-9:
                raise HandSpecError(
                    f"{where}: poses.{pname}.{j} = {v} is outside the joint range [{lo}, {hi}]"
                )
        pose_tables[pname] = values

    mount = _check_keys(raw.get("mount") or {}, {"pos", "quat"}, f"{where}: mount")
    quat = np.asarray(_floats(mount.get("quat", (1, 0, 0, 0)), 4, "mount.quat", where))
    quat = quat / np.linalg.norm(quat)
    return HandSpec(
        name=str(raw["name"]),
        mjcf=mjcf,
        side=side,
        root_body=str(raw["root_body"]),
        palm_body=str(raw["palm_body"]),
        fingers=tuple(fingers),
        wrist_joints=wrist_joints,
        wrist_actuators=wrist_acts,
        mount_pos=_floats(mount.get("pos", (0, 0, 0)), 3, "mount.pos", where),
        mount_quat=tuple(float(v) for v in quat),
        open_pose=pose_tables["open"],
        neutral_pose=pose_tables["neutral"],
        pad=_pad(raw.get("pad"), where),
        joint_ranges=ranges,
    )
