"""Hand spec: the one description of a hand that every simulating stage talks to.

A hand spec is a small YAML file beside an MJCF hand (``assets/hands/<name>/hand.yaml``). It names
the fingertip bodies and tactile pad sites, each finger's joints (and, optionally, actuators), the
wrist joints (or none: the scene builder then mounts the hand on an actuated 6-DoF wrist), open and
neutral poses and the pad's marker grid. :func:`load_hand_spec` validates it against the compiled
MJCF, so a misspelt body fails at load time with the list of valid names.

The action vector is ``a = (p, r, q)``: wrist translation (3) [m], wrist rotation (3) [rad], then
one target per finger joint in finger order (22 for a Shadow hand), whatever drives the joints:
the spec's ``coupling`` (read from the MJCF's transmissions) maps the joint targets onto the
hand's actuators (identity for a hand with one joint actuator per joint; Menagerie's Shadow Hand
drives J1 + J2 of four fingers through one fixed-tendon actuator).

Example:
    >>> spec = load_hand_spec("dexforge_right")
    >>> spec.n_action, spec.action_layout()[:3]
    (28, ('wrist_tx', 'wrist_ty', 'wrist_tz'))
"""

from __future__ import annotations

import os
import re
from collections.abc import Mapping
from pathlib import Path

import mujoco
import numpy as np

from .hand_file import (
    MAX_FINGERS,
    MIN_FINGERS,
    FingerEntry,
    HandFile,
    WristEntry,
    read_hand_file,
)
from .hand_mount import mount_chain, root_pose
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
    "MAX_FINGERS",
    "MIN_FINGERS",
    "MOUNT_WRIST_JOINTS",
    "FingerSpec",
    "HandSpec",
    "HandFile",
    "HandSpecError",
    "PadSpec",
    "available_hands",
    "hand_mjspec",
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


def _mjcf_path(path: Path, hand: HandFile, where: str) -> Path:
    """The MJCF path: relative to the hand.yaml, ``~`` and ``$VARS`` expanded; ``$DEXFORGE_SHARED``
    defaults to the ``shared`` folder beside the repository (where the project keeps hands)."""
    env = dict(os.environ)
    env.setdefault("DEXFORGE_SHARED", str(HAND_ROOT.parents[2] / "shared"))
    text = re.sub(r"\$\{(\w+)\}|\$(\w+)", lambda m: env.get(m[1] or m[2], m[0]), hand.mjcf)
    if "$" in text:
        raise HandSpecError(f"{where}: mjcf: {hand.mjcf!r} names an unset environment variable")
    mjcf = (path.parent / Path(text).expanduser()).resolve()
    if not mjcf.is_file():
        raise HandSpecError(f"{where}: mjcf file {str(mjcf)!r} does not exist")
    return mjcf


def hand_mjspec(
    mjcf: Path, added_sites=(), finger_actuators=(), gain_scale: tuple[float, float] = (1.0, 1.0)
) -> mujoco.MjSpec:
    """The hand MJCF as an editable spec: the spec's added pad sites on their bodies, and its
    finger actuators' gains scaled (``control`` in the hand.yaml).

    Args:
        mjcf: the hand MJCF.
        added_sites: (site, body, pos, quat) of each pad site the hand.yaml adds.
        finger_actuators: the finger actuators whose gains ``gain_scale`` scales.
        gain_scale: (kp factor, force-limit factor) of the finger position actuators.
    """
    spec = mujoco.MjSpec.from_file(str(mjcf))
    for name, body, pos, quat in added_sites:
        spec.body(body).add_site(name=name, pos=list(pos), quat=list(quat), group=4)
    kp, force = gain_scale
    for name in finger_actuators if (kp, force) != (1.0, 1.0) else ():
        act = spec.actuator(name)
        act.gainprm[0] *= kp
        act.biasprm[1] *= kp  # a position actuator's bias is -kp * length
        act.forcerange = [v * force for v in act.forcerange]
    return spec


def _added_sites(hand: HandFile) -> tuple:
    return tuple(
        (f.pad_site, f.tip_body, tuple(f.pad_pos), tuple(f.pad_quat))
        for f in hand.fingers
        if f.pad_pos is not None
    )


def _compile(path: Path, hand: HandFile, where: str) -> tuple[Path, mujoco.MjModel]:
    mjcf = _mjcf_path(path, hand, where)
    added = _added_sites(hand)
    try:
        if not added:
            return mjcf, mujoco.MjModel.from_xml_path(str(mjcf))
        spec = mujoco.MjSpec.from_file(str(mjcf))
        for i, f in enumerate(hand.fingers):
            if f.pad_pos is not None and spec.body(f.tip_body) is None:
                raise HandSpecError(f"{where}: fingers[{i}].tip_body names no body {f.tip_body!r}")
        return mjcf, hand_mjspec(mjcf, added).compile()
    except ValueError as exc:
        if isinstance(exc, HandSpecError):
            raise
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


def _coupling(fingers: tuple[FingerSpec, ...], check: _Checker) -> tuple:
    """Per finger actuator, the (finger joint index, coefficient) terms of its target: a joint
    actuator's joint, or a fixed tendon's joints (the coupling the MJCF defines)."""
    m = check.model
    qadr = {
        int(m.jnt_qposadr[check.need("joint", j, "fingers")]): k
        for k, j in enumerate(j for f in fingers for j in f.joints)
    }
    out = []
    for i, f in enumerate(fingers):
        for act in f.actuators:
            aid = check.need("actuator", act, f"fingers[{i}].actuators")
            key = f"{check.where}: fingers[{i}].actuators: {act!r}"
            trn, tid = m.actuator_trntype[aid], int(m.actuator_trnid[aid, 0])
            if trn == mujoco.mjtTrn.mjTRN_JOINT:
                joints = [(tid, 1.0)]
            elif trn == mujoco.mjtTrn.mjTRN_TENDON:
                adr, num = int(m.tendon_adr[tid]), int(m.tendon_num[tid])
                if any(
                    m.wrap_type[w] != mujoco.mjtWrap.mjWRAP_JOINT for w in range(adr, adr + num)
                ):
                    raise HandSpecError(
                        f"{key} drives a spatial tendon; only joint actuators "
                        "and fixed (joint) tendons are supported"
                    )
                joints = [
                    (int(m.wrap_objid[w]), float(m.wrap_prm[w])) for w in range(adr, adr + num)
                ]
            else:
                raise HandSpecError(
                    f"{key} has transmission {mujoco.mjtTrn(trn).name}; valid: "
                    "a joint or a fixed tendon"
                )
            terms = []
            for jid, coef in joints:
                k = qadr.get(int(m.jnt_qposadr[jid]))
                if k is None:
                    name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, jid)
                    raise HandSpecError(f"{key} drives joint {name!r}, which no finger lists")
                terms.append((k, coef))
            out.append(tuple(terms))
    driven = {k for terms in out for k, _ in terms}
    undriven = [j for k, j in enumerate(x for f in fingers for x in f.joints) if k not in driven]
    if undriven:
        raise HandSpecError(
            f"{check.where}: fingers: joints {undriven} have no actuator; list "
            "the actuators that drive them under the finger's actuators"
        )
    return tuple(out)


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
    hand = read_hand_file(path, where)
    mjcf, model = _compile(path, hand, where)
    check = _Checker(model, where)
    check.need("body", hand.root_body, "root_body")
    check.need("body", hand.palm_body, "palm_body")
    wrist_acts = _wrist_actuators(hand.wrist, check)
    fingers = tuple(_finger(i, f, check) for i, f in enumerate(hand.fingers))
    ranges = _joint_ranges([j for f in fingers for j in f.joints], check)
    quat = np.asarray(hand.mount.quat) / np.linalg.norm(hand.mount.quat)
    pos, strip = np.asarray(hand.mount.pos, dtype=np.float64), ()
    if hand.mount.body:
        if hand.wrist.joints:
            raise HandSpecError(f"{where}: mount.body is for hands without wrist.joints")
        keep = [hand.palm_body, *(f.tip_body for f in fingers)]
        chain = mount_chain(model, hand.root_body, hand.mount.body, keep, where)
        strip = (*chain, hand.mount.body) if chain else ()
        pos, quat = root_pose(model, hand.root_body, hand.mount.body, pos, quat)
    return HandSpec(
        name=hand.name,
        mjcf=mjcf,
        side=hand.side,
        root_body=hand.root_body,
        palm_body=hand.palm_body,
        fingers=fingers,
        wrist_joints=hand.wrist.joints,
        wrist_actuators=wrist_acts,
        mount_pos=tuple(float(v) for v in pos),
        mount_quat=tuple(float(v) for v in quat),
        open_pose=_pose("open", hand.poses.open, ranges, where),
        neutral_pose=_pose("neutral", hand.poses.neutral, ranges, where),
        pad=hand.pad,
        joint_ranges=ranges,
        coupling=_coupling(fingers, check),
        thumb=hand.thumb,
        added_sites=_added_sites(hand),
        gain_scale=(hand.control.kp_scale, hand.control.force_scale),
        seeds={
            key: {
                k: tuple(v)
                for k, v in (("height", e.height), ("azimuth", e.azimuth), ("standoff", e.standoff))
                if v
            }
            for key, e in hand.seeds.items()
        },
        mount_strip=strip,
    )
