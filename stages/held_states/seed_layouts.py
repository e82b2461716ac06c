"""IK seed layouts: where the pads go on each grasped shape, per finger role, and how a
layout maps onto a hand's fingers (:func:`hand_layout`); used by
:mod:`stages.held_states.seed_grasps` (whose docstring describes the layouts)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["LAYOUTS", "SHAPES", "GraspLayout", "hand_layout"]

SHAPES = ("sphere", "cylinder", "lying_cylinder")
"""Grasped shapes: a sphere, an upright (z-axis) cylinder, a cylinder lying along x."""


class GraspLayout(NamedTuple):
    """Where the pads go on one shape, and how the IK starts (per finger: ff mf rf lf th).

    Attributes:
        shape: one of :data:`SHAPES`.
        azimuth: pad azimuth about the shape's axis [rad] (lying cylinder: unused).
        height: sphere: elevation [rad]; cylinder: z as a fraction of the half height;
            lying cylinder: elevation of the normal above the horizontal [rad].
        along: lying cylinder: position along the axis as a fraction of the half length.
        side: lying cylinder: +1 pad on the +y side of the stick, -1 on the -y side.
        weight: IK weight of each finger's pad-centre target (0: not placed).
        orient: IK weight of each finger's pad-orientation point.
        jitter_azimuth: std of the azimuth jitter [rad].
        jitter_height: std of the height jitter (units of ``height``).
        wrist_offset: initial wrist position relative to the object centre [m].  # (3,)
        wrist_rot: initial (and posture-reference) wrist rotation rx, ry, rz [rad].
        curl: posture reference of unplaced fingers: fraction of the way from neutral to
            fully flexed (> 0) or to the open pose (< 0).
        guide: IK weight of a guide point per finger: the origin of the body before the tip
            (the last-but-one joint) goes ``guide_out`` further out along the pad normal and
            ``guide_up`` higher than the pad, so the finger wraps around the surface instead of
            passing through it (the IK knows no collisions); 0: no guide.
        guide_out: radial clearance of the guide point [m].
        guide_up: height of the guide point above the pad [m].
        standoff: per finger, the pad centre's distance off the surface [m] (a hand spec's
            ``seeds.<layout>.standoff``); empty: the caller's one standoff for every pad.
    """

    shape: str
    azimuth: tuple[float, ...]
    height: tuple[float, ...]
    along: tuple[float, ...] = (0.0,) * 5
    side: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0, -1.0)
    weight: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0, 2.0)
    orient: tuple[float, ...] = (0.5, 0.5, 0.5, 0.5, 0.5)
    jitter_azimuth: float = 0.08
    jitter_height: float = 0.08
    wrist_offset: tuple[float, float, float] = (-0.06, 0.0, 0.05)
    wrist_rot: tuple[float, float, float] = (0.0, 0.0, 0.0)
    curl: float = 0.0
    guide: tuple[float, ...] = (0.0,) * 5
    guide_out: float = 0.012
    guide_up: float = 0.025
    standoff: tuple[float, ...] = ()


_ROLE_FIELDS = ("azimuth", "height", "along", "side", "weight", "orient", "guide")
"""Layout fields with one value per finger role (ff, mf, rf, lf, th)."""


def hand_layout(layout: GraspLayout, hand, name: str = "") -> GraspLayout:
    """``layout`` with its per-finger values in the hand's finger order, by role: the hand's
    thumb (``hand.thumb``, wherever it is listed) takes the layout's thumb values, the other
    fingers the layout's finger values in order (a fifth non-thumb finger repeats the
    little finger's). A hand with fewer than four fingers besides the thumb spreads their
    azimuths evenly from the first finger's to the little finger's (a four-fingered hand's
    three fingers at 0.9, 0, -0.9 rad on the can, not 0.9, 0.3, -0.3: the latter leave the
    thumb opposing nothing and the can turns out of the grip; PickCan holds 8/16 vs 0/16);
    then the hand spec's overrides of layout ``name`` (``seeds`` in its
    hand.yaml, already in finger order).

    Raises:
        ValueError: the spec overrides a layout that :data:`LAYOUTS` does not have.
    """
    for key in hand.seeds:
        if key not in LAYOUTS:
            raise ValueError(
                f"hand spec {hand.name}: seeds.{key} is not a seed layout; layouts: "
                f"{sorted(LAYOUTS)}"
            )
    thumb = hand.thumb_index
    rows, k = [], 0
    for i in range(len(hand.fingers)):
        rows.append(4 if i == thumb else min(k, 3))
        k += i != thumb
    values = {f: tuple(float(getattr(layout, f)[r]) for r in rows) for f in _ROLE_FIELDS}
    if k < 4:  # fewer than four fingers besides the thumb: spread them over the layout's span
        fingers = [i for i in range(len(rows)) if i != thumb]
        span = np.linspace(layout.azimuth[0], layout.azimuth[3], k) if k > 1 else []
        azimuth = list(values["azimuth"])
        for i, a in zip(fingers, span if k > 1 else [np.mean(layout.azimuth[:4])], strict=True):
            azimuth[i] = float(a)
        values["azimuth"] = tuple(azimuth)
    values.update(hand.seeds.get(name, {}))
    return layout._replace(**values)


_FAN = (0.85, 0.28, -0.28, -0.85, np.pi - 0.35)
LAYOUTS: dict[str, GraspLayout] = {
    "sphere": GraspLayout("sphere", _FAN, (0.25, 0.2, 0.2, 0.25, 0.05)),
    "mug": GraspLayout("cylinder", _FAN, (0.35, 0.15, -0.05, -0.25, 0.1)),
    "cylinder": GraspLayout("cylinder", _FAN, (0.35, 0.15, -0.05, -0.25, 0.1)),
    "can": GraspLayout("cylinder", (0.9, 0.3, -0.3, -0.9, np.pi), (0.3, 0.3, 0.3, 0.1, 0.3)),
    "lying_cylinder": GraspLayout(
        "lying_cylinder",
        (0.0,) * 5,
        (0.5, 0.45, 0.45, 0.5, 0.5),
        along=(-0.4, -0.15, 0.1, 0.35, -0.1),
        orient=(0.5, 0.5, 0.5, 0.5, 0.0),
        wrist_offset=(0.0, -0.06, 0.05),
        wrist_rot=(0.0, 0.0, np.pi / 2),
    ),
    "stick_pinch": GraspLayout(
        "lying_cylinder",
        (0.0,) * 5,
        (0.2, 0.2, 0.0, 0.0, 0.2),
        along=(-0.2, 0.2, 0.0, 0.0, 0.0),
        weight=(5.0, 5.0, 0.0, 0.0, 10.0),
        orient=(2.5, 2.5, 0.0, 0.0, 2.5),
        wrist_offset=(0.0, -0.06, 0.05),
        wrist_rot=(0.0, 0.0, np.pi / 2),
        curl=-1.0,
    ),
}
"""Layouts by name (see the module docstring)."""
