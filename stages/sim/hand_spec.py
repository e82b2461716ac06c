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

from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import yaml

from .hand_types import (
    HAND_ROOT,
    MOUNT_WRIST_JOINTS,
    FingerSpec,
    HandSpec,
    HandSpecError,
    PadSpec,
)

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

_TOP_KEYS = {"name", "mjcf", "side", "root_body", "palm_body", "wrist", "mount", "fingers", "poses"}
_TOP_KEYS |= {"pad"}
_FINGER_KEYS = {"name", "joints", "tip_body", "pad_site", "actuators"}
_PAD_KEYS = {"half_size", "row_counts", "contact_radius", "max_shear"}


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
