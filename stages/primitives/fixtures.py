"""The four Task-B fixtures (issue 27): where their MJCFs are, which joint and site each skill
reads, their success tests and dense progress, and their per-episode pose ranges.

Every fixture lives in ``assets/fixtures/<name>/fixture.xml`` (dimensions, springs and sources in
its README). In a scene the fixture is attached under ``fixture/`` (see
:mod:`stages.sim.fixture_mjcf`); :class:`FixtureSpec` resolves its joint and site there.
A fixture's state is one joint coordinate ``q`` (door angle [rad], button depression [m],
rocker angle [rad]); success is ``q >= spec.goal`` and progress is ``q`` between its reset value
and the goal, clipped to [0, 1].
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, NamedTuple

import mujoco
import numpy as np

from stages.primitives.skill import SkillError
from stages.sim.fixture_mjcf import fixture_prefix

__all__ = [
    "FIXTURES",
    "FIXTURE_DIR",
    "FixtureSpec",
    "PoseRange",
    "fixture_spec",
]

FIXTURE_DIR = Path(__file__).resolve().parents[2] / "assets" / "fixtures"


class PoseRange(NamedTuple):
    """Uniform per-episode ranges of a fixture's pose on the table top.

    Attributes:
        x: world x range of the fixture origin [m].
        y: world y range [m].
        yaw: rotation range about world z [rad].
    """

    x: tuple[float, float]
    y: tuple[float, float]
    yaw: tuple[float, float]

    def sample(self, rng: np.random.Generator) -> np.ndarray:
        """(x, y, yaw), drawn in that order.  # (3,)"""
        lo = np.array([self.x[0], self.y[0], self.yaw[0]])
        hi = np.array([self.x[1], self.y[1], self.yaw[1]])
        return lo + (hi - lo) * rng.random(3)

    def corners(self) -> np.ndarray:
        """The 8 extreme poses (x, y, yaw).  # (8, 3)"""
        return np.array([(x, y, w) for x in self.x for y in self.y for w in self.yaw])

    @classmethod
    def of(cls, value, what: str) -> PoseRange:
        """A pose range from a PoseRange, a mapping ``{x, y, yaw}`` or three (low, high)
        pairs (as params.yaml gives them), checked.

        Raises:
            SkillError: not three finite (low <= high) pairs.
        """
        if isinstance(value, Mapping):
            extra = sorted(set(value) - set(cls._fields))
            if extra:
                raise SkillError(f"{what}: unknown pose range keys {extra}; valid: x, y, yaw")
        try:
            if isinstance(value, Mapping):
                value = [value[k] for k in cls._fields]
            out = cls(*(tuple(float(v) for v in pair) for pair in value))
            if any(len(pair) != 2 for pair in out):
                raise ValueError
        except (TypeError, ValueError, KeyError):
            raise SkillError(
                f"{what}: poses must be (low, high) ranges of x, y [m] and yaw [rad], got {value!r}"
            ) from None
        out.check(what)
        return out

    def check(self, what: str) -> None:
        for key, (lo, hi) in zip(("x", "y", "yaw"), self, strict=True):
            if not (np.isfinite(lo) and np.isfinite(hi) and lo <= hi):
                raise SkillError(
                    f"{what}: pose range {key} must be finite (low <= high), got {(lo, hi)}"
                )


@dataclass(frozen=True)
class FixtureSpec:
    """One fixture and what its skill reads.

    Attributes:
        name: folder name under ``assets/fixtures``.
        joint: the articulated joint whose coordinate is the fixture state.
        site: the site the expert acts at (``grip``: where hooked fingers sit; ``press``: where
            a fingertip presses).
        mode: how the expert operates it: ``"hook"`` (pull a bar handle along the hinge arc) or
            ``"press"`` (press down at the site).
        reset_q: joint coordinate at reset (closed door, released button, switch off).
        goal: success when the joint coordinate reaches this.
        poses: default per-episode pose ranges (reachable by the hand from its start pose).
        detent: coordinate past which a detent has been overcome (microwave latch, rocker
            centre); None without a detent. Only refines the failure reason.
        reasons: failure reasons (not started or held by the detent, under way).
    """

    name: str
    joint: str
    site: str
    mode: Literal["hook", "press"]
    reset_q: float
    goal: float
    poses: PoseRange
    detent: float | None = None
    reasons: tuple[str, str] = ("closed", "partly_open")

    @property
    def mjcf(self) -> Path:
        return FIXTURE_DIR / self.name / "fixture.xml"

    def ids(self, model: mujoco.MjModel, k: int | None = 0) -> tuple[int, int, int]:
        """(qpos address, dof address, site id) of the joint and site of the scene's fixture
        ``k`` (None: the fixture's own model, names without a prefix)."""
        prefix = "" if k is None else fixture_prefix(k)
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, prefix + self.joint)
        sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, prefix + self.site)
        if jid < 0 or sid < 0:
            raise SkillError(f"scene has no fixture {self.name!r} under prefix {prefix!r}")
        return int(model.jnt_qposadr[jid]), int(model.jnt_dofadr[jid]), int(sid)

    def state(self, model: mujoco.MjModel, data: mujoco.MjData, k: int | None = 0) -> float:
        """The fixture's joint coordinate."""
        return float(data.qpos[self.ids(model, k)[0]])

    def success(self, model: mujoco.MjModel, data: mujoco.MjData, k: int | None = 0) -> bool:
        """The fixture's success test: the joint coordinate has reached the goal."""
        return self.state(model, data, k) >= self.goal

    def progress(self, model: mujoco.MjModel, data: mujoco.MjData, k: int | None = 0) -> float:
        """Joint coordinate from reset (0) to goal (1), clipped."""
        return self.progress_at(self.state(model, data, k))

    def progress_at(self, q: float) -> float:
        """Progress of joint coordinate ``q``."""
        return float(np.clip((q - self.reset_q) / (self.goal - self.reset_q), 0.0, 1.0))

    def failure_at(self, q: float) -> str:
        """Why joint coordinate ``q`` is not a success (``""`` when it is)."""
        if q >= self.goal:
            return ""
        held = self.detent is not None and q < self.detent
        return self.reasons[0] if held or self.progress_at(q) < 0.05 else self.reasons[1]


FIXTURES: dict[str, FixtureSpec] = {
    "door": FixtureSpec(
        name="door",
        joint="hinge",
        site="grip",
        mode="hook",
        reset_q=0.0,
        goal=0.6,
        poses=PoseRange(x=(0.06, 0.12), y=(0.06, 0.14), yaw=(-0.2, 0.2)),
        reasons=("door_closed", "door_partly_open"),
    ),
    "push_button": FixtureSpec(
        name="push_button",
        joint="plunger",
        site="press",
        mode="press",
        reset_q=0.0,
        goal=0.006,
        poses=PoseRange(x=(-0.02, 0.08), y=(-0.08, 0.08), yaw=(-np.pi, np.pi)),
        reasons=("not_pressed", "not_clicked"),
    ),
    "microwave": FixtureSpec(
        name="microwave",
        joint="hinge",
        site="grip",
        mode="hook",
        reset_q=0.0,
        goal=0.7,
        poses=PoseRange(x=(0.05, 0.08), y=(0.12, 0.2), yaw=(-0.15, 0.15)),
        detent=0.12,
        reasons=("latched", "door_partly_open"),
    ),
    "rocker_switch": FixtureSpec(
        name="rocker_switch",
        joint="rocker",
        site="press",
        mode="press",
        reset_q=-0.26,
        goal=0.2,
        poses=PoseRange(x=(-0.02, 0.08), y=(-0.08, 0.08), yaw=(-0.4, 0.4)),
        detent=0.0,
        reasons=("switch_off", "switch_between"),
    ),
}
"""Fixture name -> spec."""


def fixture_spec(name: str) -> FixtureSpec:
    """The spec of fixture ``name``.

    Raises:
        SkillError: unknown name (the message lists the valid ones).
    """
    if name not in FIXTURES:
        raise SkillError(f"unknown fixture {name!r}; valid: {', '.join(FIXTURES)}")
    return FIXTURES[name]
