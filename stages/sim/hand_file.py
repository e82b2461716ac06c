"""The schema of a hand.yaml: its sections as validated dataclasses, and the reader.

:func:`read_hand_file` parses a hand.yaml and checks it against :class:`HandFile` with the
project's config validator (:func:`pipeline.schema.build_config`): unknown keys, wrong types and
out-of-range values are one-line errors naming the key. :mod:`stages.sim.hand_spec` then checks
the names against the compiled MJCF.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from pipeline.schema import Validated, build_config, param, required

from .hand_types import HandSpecError, PadSpec

__all__ = [
    "MAX_FINGERS",
    "MIN_FINGERS",
    "ControlEntry",
    "FingerEntry",
    "HandFile",
    "MountEntry",
    "PosesEntry",
    "SeedEntry",
    "WristEntry",
    "read_hand_file",
]

MIN_FINGERS, MAX_FINGERS = 1, 6
"""Finger counts a hand spec may have (release sweeps all 2^F finger masks)."""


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
    pad_pos: tuple[float, float, float] | None = param(
        None,
        "Add pad_site to tip_body at this position in tip_body's frame [m] (for an MJCF without "
        "pad sites; None: the MJCF has the site).",
    )
    pad_quat: tuple[float, float, float, float] = param(
        (1.0, 0.0, 0.0, 0.0),
        "Orientation (w, x, y, z) of an added pad site in tip_body's frame: pad x toward the "
        "tip, z out of the pad.",
    )


@dataclass(frozen=True)
class MountEntry(Validated, section="mount", error=HandSpecError):
    """A hand.yaml's ``mount``: where a wrist-less hand sits in the mounted wrist frame."""

    pos: tuple[float, float, float] = param(
        (0.0, 0.0, 0.0),
        "Position of root_body in the mounted wrist frame (x: world y, y: world z, z: world x, "
        "the way the fingers point, at zero action) [m].",
    )
    quat: tuple[float, float, float, float] = param(
        (1.0, 0.0, 0.0, 0.0), "Orientation (w, x, y, z) of root_body (normalized on load)."
    )
    body: str = param(
        "",
        "Mount the hand at this body of its tree instead of at root_body (e.g. the palm of a "
        "hand rooted at its forearm): the bodies above it lose their geoms, joints (with their "
        "actuators) and mass; pos and quat are then this body's pose in the mounted wrist frame.",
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
class ControlEntry(Validated, section="control", error=HandSpecError):
    """A hand.yaml's ``control``: per-hand gains of its finger position actuators, as factors
    on the MJCF's (a hand whose fingers are too weak to hold what the stages grasp)."""

    kp_scale: float = param(1.0, "Factor on every finger actuator's kp.", range=(0.0, None))
    force_scale: float = param(
        1.0, "Factor on every finger actuator's force limit.", range=(0.0, None)
    )

    def check(self) -> None:
        if self.kp_scale <= 0 or self.force_scale <= 0:
            raise HandSpecError(
                f"control.kp_scale and control.force_scale must be > 0, got {self.kp_scale}, "
                f"{self.force_scale}"
            )


@dataclass(frozen=True)
class SeedEntry(Validated, section="seeds", error=HandSpecError):
    """A hand.yaml's override of one IK seed layout (``seeds.<layout>``,
    :data:`stages.held_states.seed_grasps.LAYOUTS`): per finger, in the spec's finger order,
    where its pad goes; an empty list keeps the layout's value."""

    height: tuple[float, ...] = param(
        (), "Pad height per finger (the layout's units: elevation or fraction of half height)."
    )
    azimuth: tuple[float, ...] = param((), "Pad azimuth per finger about the shape's axis [rad].")
    standoff: tuple[float, ...] = param(
        (),
        "Pad standoff per finger: the IK puts the pad centre this far off the surface along its "
        "normal [m] (the layout's default: 0.006); the squeeze closes the rest.",
    )


@dataclass(frozen=True)
class HandFile(Validated, section="hand", error=HandSpecError):
    """The schema of a hand.yaml (checked by :func:`pipeline.schema.build_config`)."""

    name: str = required("Hand name.")
    mjcf: str = required("The hand MJCF, relative to the hand.yaml.")
    root_body: str = required("The hand's outermost body.")
    palm_body: str = required("The palm body.")
    fingers: tuple[FingerEntry, ...] = required("Fingers in tactile-field and action order.")
    thumb: str = required(
        "Name of the thumb: the finger the others oppose (grasp modes, contact normals, IK "
        "seed layouts); any finger of the list."
    )
    side: str = param("right", "Which hand.", choices=("right", "left"))
    wrist: WristEntry = param(WristEntry(), "The MJCF's own wrist, if any.")
    mount: MountEntry = param(MountEntry(), "Mounting of a wrist-less hand.")
    poses: PosesEntry = param(PosesEntry(), "Open and neutral poses.")
    pad: PadSpec = param(PadSpec(), "Tactile pad geometry.")
    control: ControlEntry = param(ControlEntry(), "Finger actuator gain factors.")
    seeds: dict[str, SeedEntry] = param(
        {}, "Per IK seed layout name: where this hand's pads go (overrides; see SeedEntry)."
    )

    def check(self) -> None:
        names = [f.name for f in self.fingers]
        if not MIN_FINGERS <= len(names) <= MAX_FINGERS:
            raise HandSpecError(
                f"fingers: a hand needs {MIN_FINGERS} to {MAX_FINGERS} fingers (release sweeps "
                f"all 2^F finger masks), got {len(names)}: {names}"
            )
        if len(set(names)) != len(names):
            raise HandSpecError(f"finger names must be unique, got {names}")
        if self.thumb not in names:
            raise HandSpecError(f"thumb: {self.thumb!r} is not a finger; fingers: {names}")
        for key, entry in self.seeds.items():
            for field_name in ("height", "azimuth", "standoff"):
                values = getattr(entry, field_name)
                if values and len(values) != len(names):
                    raise HandSpecError(
                        f"seeds.{key}.{field_name}: one value per finger ({names}), got "
                        f"{len(values)}"
                    )
        joints = [j for f in self.fingers for j in f.joints]
        if len(set(joints)) != len(joints):
            raise HandSpecError(f"a joint is listed under two fingers: {joints}")


def read_hand_file(path: Path, where: str) -> HandFile:
    """The hand.yaml at ``path`` parsed and checked against :class:`HandFile`."""
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise HandSpecError(f"{where}: invalid YAML ({exc})") from None
    if not isinstance(raw, dict):
        raise HandSpecError(f"{where}: expected a mapping, got {type(raw).__name__}")
    optional = {
        "wrist",
        "mount",
        "poses",
        "pad",
        "control",
        "seeds",
    }  # an empty section (null) takes the defaults
    raw = {k: v for k, v in raw.items() if not (k in optional and v is None)}
    try:
        return build_config(HandFile, raw, "", error=HandSpecError)
    except HandSpecError as exc:
        raise HandSpecError(f"{where}: {exc}") from None
