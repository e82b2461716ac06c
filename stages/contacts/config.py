"""Configuration of the contacts stage (frozen dataclasses validated by field metadata).

The nested ``table`` and ``sim`` sections mirror :class:`stages.sim.scene.TableParams` and
:class:`stages.sim.scene.SimParams`; downstream stages rebuild the same scene from
:attr:`ContactsConfig.scene` with :func:`stages.sim.scene_config.scene_from_config`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from pipeline.config import Validated, param
from stages.sim.scene import SimParams, TableParams

__all__ = [
    "GRASP_MODES",
    "LATE_MODES",
    "MODES",
    "ContactsConfig",
    "SceneConfig",
    "SimConfig",
    "TableConfig",
]

MODES = ("push", "grasp", "hold")
"""Sampling modes: ``push`` (DexMove's pushes), ``grasp`` (thumb-versus-fingers grasps with
the thumb free: the pinches DexMove's demonstrations carry objects with) and ``hold``
(DexCompose's retention grasps: the same sampler with the thumb held near its opposing
posture, ``hold_thumb_posture_weight``, so that a squeeze presses it against the fingers)."""
GRASP_MODES = ("grasp", "hold")
"""Modes sampled by the grasp sampler (:mod:`stages.contacts.grasp`) and checked for opposition."""
LATE_MODES = ("hold",)
"""Modes whose samples follow every object's samples of the other modes (their config_ids and
draws come after them), so enabling one leaves the other modes' rows bit for bit unchanged."""


@dataclass(frozen=True)
class TableConfig(Validated, section="contacts.table"):
    """The table (mirrors :class:`stages.sim.scene.TableParams`)."""

    size: tuple[float, float] = param((0.8, 0.8), "Table top extents along x, y in [m].")
    height: float = param(0.4, "Table top height above the floor in [m].", range=(0.01, 2.0))
    friction: tuple[float, float, float] = param(
        (0.8, 0.005, 0.0001), "Sliding, torsional, rolling friction of the table."
    )

    def check(self) -> None:
        self.params()  # the scene's own checks

    def params(self) -> TableParams:
        """As the scene builder's parameters."""
        return TableParams(size=self.size, height=self.height, friction=self.friction)


@dataclass(frozen=True)
class SimConfig(Validated, section="contacts.sim"):
    """Simulation options (mirrors :class:`stages.sim.scene.SimParams`)."""

    timestep: float = param(0.002, "Physics timestep in [s].", range=(1e-5, 0.02))
    cone: str = param("pyramidal", "Friction cone.", choices=("pyramidal", "elliptic"))
    impratio: float = param(1.0, "Frictional to normal impedance ratio.", range=(1.0, 100.0))
    iterations: int = param(50, "Main solver iterations.", range=(1, 1000))
    ls_iterations: int = param(20, "Line-search iterations.", range=(1, 1000))
    solver: str = param("newton", "Constraint solver.", choices=("newton", "cg"))
    integrator: str = param(
        "implicitfast", "Integrator.", choices=("euler", "implicitfast", "implicit", "rk4")
    )
    hand_gravcomp: bool = param(True, "Compensate gravity on every hand body.")
    multiccd: bool = param(False, "Multiple contact points for convex-convex collisions.")

    def params(self) -> SimParams:
        """As the scene builder's parameters."""
        return SimParams(**dataclasses.asdict(self))


@dataclass(frozen=True)
class SceneConfig(Validated, section="contacts"):
    """What any stage needs to rebuild the contacts stage's scene."""

    hand: str = param("dexforge_right", "Hand name (assets/hands/<name>) or hand.yaml path.")
    table: TableConfig = param(TableConfig(), "The table.")
    sim: SimConfig = param(SimConfig(), "Simulation options.")


@dataclass(frozen=True)
class ContactsConfig(Validated, section="contacts"):
    """Every parameter of the contacts stage; the defaults are params.yaml's default profile."""

    hand: str = param("dexforge_right", "Hand name (assets/hands/<name>) or hand.yaml path.")
    modes: tuple[str, ...] = param(
        ("push", "grasp"),
        "Sampling modes to run. hold (DexCompose's retention grasps) is read only by held_states "
        "with grasp_source contacts; the held-state libraries come from IK seeds and the "
        "policies (held_policy), so it is off unless asked for.",
        choices=MODES,
    )
    push_samples: int = param(32, "Push-mode samples per object.", range=(0, 10_000_000))
    grasp_samples: int = param(32, "Grasp-mode samples per object.", range=(0, 10_000_000))
    hold_samples: int = param(
        16,
        "Hold-mode samples per object (held_states.max_attempts per skill's object).",
        range=(0, 10_000_000),
    )
    chunk_size: int = param(
        256,
        "Samples per work item (does not change results); the batched IK solves a chunk at once.",
        range=(1, 4096),
    )
    num_shards: int = param(1, "Shards the work items are split into.", range=(1, 100_000))
    seed: int = param(
        0, "Base seed; per-sample seeds come from (seed, sample index).", range=(0, 2**31 - 1)
    )
    # --- sampling ------------------------------------------------------------------------
    noise_sigma: float = param(
        0.004,
        "Std of the Gaussian noise eps on each finger's displacement d in [m].",
        range=(0.0, 0.05),
    )
    standoff: tuple[float, float] = param(
        (0.0, 0.015),
        "Range of the initial pads' distance outside the surface in [m].",
        range=(-0.02, 0.1),
    )
    push_fingers: tuple[int, int] = param(
        (1, 3), "Range of contacting fingertips in push mode.", range=(1, 5)
    )
    grasp_fingers: tuple[int, int] = param(
        (1, 4), "Range of fingers opposing the thumb in grasp mode.", range=(1, 4)
    )
    grasp_noise_sigma: float = param(
        0.001,
        "Grasp mode: std of the noise on the targets (the surface points nearest the pads of "
        "the closed hand) in [m].",
        range=(0.0, 0.05),
    )
    # --- optimisation --------------------------------------------------------------------
    solver: str = param(
        "batched",
        "IK solver: the batched solver or the mink reference loop.",
        choices=("batched", "mink"),
    )
    max_iters: int = param(60, "Most IK iterations per configuration.", range=(1, 10_000))
    ik_tol: float = param(
        5e-4, "IK stops once every pad is within this distance in [m].", range=(1e-6, 0.01)
    )
    align_depth: float = param(
        0.02, "Alignment point depth behind the pad in [m].", range=(0.001, 0.1)
    )
    align_weight: float = param(0.5, "Weight of the pad-normal alignment targets.", range=(0.0, 10))
    grasp_max_iters: int = param(150, "Grasp mode: most IK iterations.", range=(1, 10_000))
    fit_stall_rel: float = param(
        0.01,
        "Grasp modes: a sampler fit's IK stops (not converged) once its objective fell by "
        "less than this fraction over fit_stall_window iterations (every other solve: 0.01 "
        "over 5). Most fits stall short of their targets: 0.03 over 3 iterations cut the CPU "
        "per accepted grasp ~1.15x but let pinches through whose thumb is no longer between "
        "the two fingers (README, Profile cost).",
        range=(0.0, 1.0),
    )
    grasp_tries: int = param(
        16,
        "Grasp mode: most start poses a sample draws (its fits walked in order until one "
        "grasps; the last one tried makes the sample). Fits of late start poses rarely grasp: "
        "8 cut the CPU per accepted grasp row for fewer accepted rows of the same quality "
        "(the full profile's setting; README, Profile cost).",
        range=(1, 1000),
    )
    hold_tries: int = param(
        16,
        "Hold mode: grasp_tries of its samples. Around round objects its fits first hold the "
        "thumb and fall back to the free thumb (which cannot squeeze) only after every held "
        "fit failed; fewer start poses leave more samples with the free thumb's fits.",
        range=(1, 1000),
    )
    grasp_place_first: bool = param(
        False,
        "Grasp modes: around a round object a start pose's pads are first placed onto the "
        "surface by the IK and closed along the curl only where that fails, as on a flat "
        "face (False: the curl closure first). Placed fits pass the sampler's filters far "
        "more often on round objects, so a grasp sample costs ~2.4x less CPU per accepted "
        "row, but fewer are accepted and they have fewer contacts and lower closure quality "
        "(README, Profile cost); the hold mode gains nothing.",
    )
    fit_stall_window: int = param(
        5, "Grasp modes: iterations over which a sampler fit's progress is checked.", range=(1, 100)
    )
    wrist_weight: float = param(
        0.02,
        "Posture weight of the wrist slides toward the sampled wrist [1/m].",
        range=(0.0, 10.0),
    )
    wrist_rot_weight: float = param(
        0.002,
        "Posture weight of the wrist hinges toward the sampled wrist [1/rad].",
        range=(0.0, 10.0),
    )
    finger_posture_weight: float = param(
        3e-4,
        "Posture weight of contacting finger joints toward neutral [1/rad].",
        range=(0.0, 1.0),
    )
    thumb_posture_weight: float = param(
        3e-4,
        "Posture weight of the contacting thumb's joints toward neutral [1/rad] (every IK "
        "solve but the grasp mode's fits around round objects).",
        range=(0.0, 1.0),
    )
    grasp_thumb_posture_weight: float = param(
        3e-4,
        "Grasp mode: posture weight of the thumb's joints toward neutral [1/rad] in the fits "
        "around round objects; where such a fit's grasp fails the acceptance check, the "
        "sample falls back to fits with thumb_posture_weight (equal to it: off). Near 0 the "
        "IK often reaches the thumb's target with its opposition joint at the limit and its "
        "tip joints bent back, where a squeeze presses no harder; a thumb held near its "
        "opposing posture is the hold mode's (hold_thumb_posture_weight).",
        range=(0.0, 1.0),
    )
    hold_thumb_posture_weight: float = param(
        0.02,
        "Hold mode: grasp_thumb_posture_weight of its samples [1/rad] (the thumb held near "
        "its opposing posture, so that a squeeze presses it against the fingers).",
        range=(0.0, 1.0),
    )
    repair_iters: int = param(
        8,
        "Push mode: collision-repair iterations (penetration penalties) after the IK (0: no "
        "repair). Most push repairs that succeed do so in their first step; later unbounded "
        "steps mostly fail and cost more (README, Contacts at full scale).",
        range=(0, 100),
    )
    grasp_repair_iters: int = param(
        24,
        "Grasp and hold modes: collision-repair iterations (trust-region steps of at most 2 cm "
        "or 2 cm-rad per dof) after the IK (0: no repair).",
        range=(0, 100),
    )
    # --- acceptance ------------------------------------------------------------------------
    pad_tolerance: float = param(
        0.002, "Largest distance of a contacting pad to the surface in [m].", range=(1e-5, 0.02)
    )
    pad_depth: float = param(
        0.002,
        "Largest penetration of a contacting pad into the object in [m].",
        range=(0.0, 0.02),
    )
    penetration_tolerance: float = param(
        0.001,
        "Largest penetration of any other hand geom into object or table in [m].",
        range=(0.0, 0.02),
    )
    clearance: float = param(
        0.003,
        "Smallest distance of a non-contacting fingertip to the object in [m].",
        range=(0.0, 0.05),
    )
    opposition: float = param(
        -0.3,
        "Grasp mode: largest dot product of thumb and finger contact normals.",
        range=(-1.0, 1.0),
    )
    table: TableConfig = param(TableConfig(), "The table.")
    sim: SimConfig = param(SimConfig(), "Simulation options.")

    def check(self) -> None:
        if not self.modes or len(set(self.modes)) != len(self.modes):
            raise ValueError(f"contacts.modes must be distinct values of {MODES}, got {self.modes}")
        for key in ("standoff", "push_fingers", "grasp_fingers"):
            lo, hi = getattr(self, key)
            if lo > hi:
                raise ValueError(f"contacts.{key}={(lo, hi)} must be (low, high) with low <= high")

    def sampling(self, mode: str) -> ContactsConfig:
        """The config a mode's samples are drawn with (hold: the grasp sampler's parameters
        with the hold mode's values)."""
        if mode != "hold":
            return self
        return dataclasses.replace(self, grasp_thumb_posture_weight=self.hold_thumb_posture_weight)

    def for_mode(self, mode: str) -> ContactsConfig:
        """The config the IK and repair of a mode use (grasp and hold: the grasp iteration
        limit)."""
        if mode not in GRASP_MODES:
            return self
        return dataclasses.replace(self.sampling(mode), max_iters=self.grasp_max_iters)

    def tries(self, mode: str) -> int:
        """Most start poses a sample of a grasp mode draws."""
        return self.hold_tries if mode == "hold" else self.grasp_tries

    def samples(self, mode: str) -> int:
        """Samples per object of a mode."""
        return {"push": self.push_samples, "grasp": self.grasp_samples, "hold": self.hold_samples}[
            mode
        ]

    @property
    def scene(self) -> SceneConfig:
        """The scene part of this config."""
        return SceneConfig(hand=self.hand, table=self.table, sim=self.sim)
