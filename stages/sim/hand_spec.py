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

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
import yaml

from pipeline.schema import Validated, build_config, param, required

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
    "HandFile",
    "HandSpecError",
    "PadSpec",
    "available_hands",
    "load_hand_spec",
]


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


@dataclass(frozen=True)
class WristEntry(Validated, section="wrist", error=HandSpecError):
    """A hand.yaml's ``wrist``: the MJCF's own 6-DoF wrist, or none."""

    joints: tuple[str, ...] = param(
        (),
        "The wrist joints tx, ty, tz, rx, ry, rz; none: the scene builder mounts the hand on an "
        "actuated 6-DoF wrist.",
    )
    actuators: tuple[str, ...] = param(
        (), "Their actuators (default: each joint's joint actuator)."
    )

    def check(self) -> None:
        if self.joints and len(self.joints) != 6:
            raise HandSpecError(
                "wrist.joints must list 6 joints (tx, ty, tz, rx, ry, rz) or none, "
                f"got {len(self.joints)}"
            )


@dataclass(frozen=True)
class FingerEntry(Validated, section="finger", error=HandSpecError):
    """One entry of a hand.yaml's ``fingers``."""

    name: str = required("Short finger name (ff, mf, rf, lf, th).")
    joints: tuple[str, ...] = required("The finger's joints, proximal to distal.")
    tip_body: str = required("The distal body that carries the tactile pad.")
    pad_site: str = required("Site on tip_body whose frame is the pad frame.")
    actuators: tuple[str, ...] | None = param(
        None, "The finger's actuators in action order (default: each joint's joint actuator)."
    )


@dataclass(frozen=True)
class MountEntry(Validated, section="mount", error=HandSpecError):
    """A hand.yaml's ``mount``: where a wrist-less hand sits in the mounted wrist frame."""

    pos: tuple[float, float, float] = param((0.0, 0.0, 0.0), "Position of root_body [m].")
    quat: tuple[float, float, float, float] = param(
        (1.0, 0.0, 0.0, 0.0), "Orientation (w, x, y, z) of root_body (normalized on load)."
    )

    def check(self) -> None:
        for key in ("pos", "quat"):
            value = getattr(self, key)
            if not np.all(np.isfinite(value)):
                raise HandSpecError(f"mount.{key} must be finite numbers, got {value!r}")
        if not np.any(self.quat):
            raise HandSpecError(f"mount.quat must not be zero, got {self.quat!r}")


@dataclass(frozen=True)
class PosesEntry(Validated, section="poses", error=HandSpecError):
    """A hand.yaml's ``poses``: finger joint -> angle [rad]; joints not listed are 0."""

    open: dict[str, float] = param({}, "The open hand.")
    neutral: dict[str, float] = param({}, "The relaxed hand.")


@dataclass(frozen=True)
class HandFile(Validated, section="hand", error=HandSpecError):
    """The schema of a hand.yaml (checked by :func:`pipeline.schema.build_config`)."""

    name: str = required("Hand name.")
    mjcf: str = required("The hand MJCF, relative to the hand.yaml.")
    root_body: str = required("The hand's outermost body.")
    palm_body: str = required("The palm body.")
    fingers: tuple[FingerEntry, ...] = required("Fingers in tactile-field and action order.")
    side: str = param("right", "Which hand.", choices=("right", "left"))
    wrist: WristEntry = param(WristEntry(), "The MJCF's own wrist, if any.")
    mount: MountEntry = param(MountEntry(), "Mounting of a wrist-less hand.")
    poses: PosesEntry = param(PosesEntry(), "Open and neutral poses.")
    pad: PadSpec = param(PadSpec(), "Tactile pad geometry.")

    def check(self) -> None:
        if not self.fingers:
            raise HandSpecError("fingers must be a non-empty list")
        names = [f.name for f in self.fingers]
        if len(set(names)) != len(names):
            raise HandSpecError(f"finger names must be unique, got {names}")
        joints = [j for f in self.fingers for j in f.joints]
        if len(set(joints)) != len(joints):
            raise HandSpecError(f"a joint is listed under two fingers: {joints}")


def _read(path: Path, where: str) -> HandFile:
    """The hand.yaml at ``path`` parsed and checked against :class:`HandFile`."""
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise HandSpecError(f"{where}: invalid YAML ({exc})") from None
    if not isinstance(raw, dict):
        raise HandSpecError(f"{where}: expected a mapping, got {type(raw).__name__}")
    optional = {"wrist", "mount", "poses", "pad"}  # an empty section (null) takes the defaults
    raw = {k: v for k, v in raw.items() if not (k in optional and v is None)}
    try:
        return build_config(HandFile, raw, "", error=HandSpecError)
    except HandSpecError as exc:
        raise HandSpecError(f"{where}: {exc}") from None


def _compile(path: Path, hand: HandFile, where: str) -> tuple[Path, mujoco.MjModel]:
    mjcf = (path.parent / hand.mjcf).resolve()
    if not mjcf.is_file():
        raise HandSpecError(f"{where}: mjcf file {str(mjcf)!r} does not exist")
    try:
        return mjcf, mujoco.MjModel.from_xml_path(str(mjcf))
    except ValueError as exc:
        raise HandSpecError(f"{where}: MJCF does not compile: {exc}") from None


def _wrist_actuators(wrist: WristEntry, check: _Checker) -> tuple[str, ...]:
    acts = wrist.actuators
    if wrist.joints and not acts:
        acts = tuple(check.joint_actuator(j, "wrist.joints") for j in wrist.joints)
    for a in acts:
        check.need("actuator", a, "wrist.actuators")
    return acts


def _finger(i: int, entry: FingerEntry, check: _Checker) -> FingerSpec:
    for j in entry.joints:
        check.need("joint", j, f"fingers[{i}].joints")
    tip = check.need("body", entry.tip_body, f"fingers[{i}].tip_body")
    site = check.need("site", entry.pad_site, f"fingers[{i}].pad_site")
    if check.model.site_bodyid[site] != tip:
        raise HandSpecError(
            f"{check.where}: fingers[{i}]: pad_site {entry.pad_site!r} is not on tip_body "
            f"{entry.tip_body!r}"
        )
    acts = entry.actuators
    if acts is None:
        acts = tuple(check.joint_actuator(j, f"fingers[{i}].joints") for j in entry.joints)
    for a in acts:
        check.need("actuator", a, f"fingers[{i}].actuators")
    return FingerSpec(entry.name, entry.joints, entry.tip_body, entry.pad_site, acts)


def _joint_ranges(joints: list[str], check: _Checker) -> dict[str, tuple[float, float]]:
    """Finger joint -> (low, high) [rad] from the MJCF (unlimited: +-pi)."""
    m, ranges = check.model, {}
    for j in joints:
        jid = check.need("joint", j, "fingers")
        lo, hi = m.jnt_range[jid] if m.jnt_limited[jid] else (-np.pi, np.pi)
        ranges[j] = (float(lo), float(hi))
    return ranges


def _pose(name: str, table: Mapping[str, float], ranges: Mapping, where: str) -> dict:
    unknown = sorted(set(table) - set(ranges))
    if unknown:
        raise HandSpecError(
            f"{where}: poses.{name}: unknown key(s) {unknown}; valid keys: {sorted(ranges)}"
        )
    for j, v in table.items():
        lo, hi = ranges[j]
        if not lo - 1e-9 <= v <= hi + 1e-9:
            raise HandSpecError(
                f"{where}: poses.{name}.{j} = {v} is outside the joint range [{lo}, {hi}]"
            )
    return dict(table)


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
    hand = _read(path, where)
    mjcf, model = _compile(path, hand, where)
    check = _Checker(model, where)
    check.need("body", hand.root_body, "root_body")
    check.need("body", hand.palm_body, "palm_body")
    wrist_acts = _wrist_actuators(hand.wrist, check)
    fingers = tuple(_finger(i, f, check) for i, f in enumerate(hand.fingers))
    ranges = _joint_ranges([j for f in fingers for j in f.joints], check)
    quat = np.asarray(hand.mount.quat) / np.linalg.norm(hand.mount.quat)
    return HandSpec(
        name=hand.name,
        mjcf=mjcf,
        side=hand.side,
        root_body=hand.root_body,
        palm_body=hand.palm_body,
        fingers=fingers,
        wrist_joints=hand.wrist.joints,
        wrist_actuators=wrist_acts,
        mount_pos=hand.mount.pos,
        mount_quat=tuple(float(v) for v in quat),
        open_pose=_pose("open", hand.poses.open, ranges, where),
        neutral_pose=_pose("neutral", hand.poses.neutral, ranges, where),
        pad=hand.pad,
        joint_ranges=ranges,
    )
