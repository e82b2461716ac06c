"""Parameters of the evaluate stage (closed-loop relocation on held-out objects)."""

from __future__ import annotations

from dataclasses import dataclass

from pipeline.config import Validated, param
from stages.evaluate.methods import DEFAULT_METHODS, METHODS, SPECS
from stages.relocation.task import PINCH_SQUEEZE, TaskSpec

__all__ = ["METHODS", "EvaluateConfig"]


@dataclass(frozen=True)
class EvaluateConfig(Validated, section="evaluate"):
    """Every parameter of the evaluate stage; the defaults are params.yaml's default profile.

    The objects are ``decompose.split``'s validation or test part (``split``; one source of
    truth, read through :func:`stages.train.reader.object_split`).
    Friction A is the contacts stage's table friction (seen in training), B is
    ``friction_unseen``.
    """

    num_shards: int = param(1, "Shards over the rollouts.", range=(1, 100_000))
    seed: int = param(
        0, "Base seed; a task's goal comes from (seed, task index).", range=(0, 2**31 - 1)
    )
    methods: tuple[str, ...] = param(
        DEFAULT_METHODS,
        "Methods to evaluate (stages.evaluate.methods: closed_loop is the paper's learned "
        "chain, closed_loop+refine the disclosed privileged variant; no_desired_force and "
        "no_tactile need their models in train.models).",
        choices=METHODS,
    )
    split: str = param(
        "validation",
        "Which objects of decompose.split to evaluate: validation (every tuning run) or test (once "
        "per change, the closing tables; docs/experiments.md).",
        choices=("validation", "test"),
    )
    episodes_per_cell: int = param(
        6,
        "Rollouts per (yaw bin, friction) cell and method; episode j of a cell runs object "
        "j mod (objects) of the split, in distance bin (j div objects) mod (distance bins "
        "within goal_distance).",
        range=(1, 100_000),
    )
    yaw_bins: tuple[float, ...] = param(
        (0.0, 30.0, 60.0, 90.0), "Edges of the initial yaw-error bins [deg].", range=(0.0, 180.0)
    )
    distance_bins: tuple[float, ...] = param(
        (0.0, 0.15, 0.30, 0.45),
        "Edges of the goal-distance bins [m] (the paper's 0-15, 15-30, 30-45 cm); goals are "
        "drawn in the bins' overlap with goal_distance, completion times reported per bin.",
        range=(0.0, 2.0),
    )
    friction_unseen: float = param(
        0.4, "Sliding friction B of the table (unseen).", range=(0.01, 5.0)
    )
    goal_distance: tuple[float, float] = param(
        (0.05, 0.09), "Range of the goal's distance from the start [m].", range=(0.0, 0.5)
    )
    success_position: float = param(
        0.02, "Success: final position error below [m].", range=(1e-4, 1.0)
    )
    success_yaw: float = param(10.0, "Success: final yaw error below [deg].", range=(0.1, 180.0))
    max_time: float = param(
        2.0,
        "Rollout time limit [s] at zero goal distance; the limit grows with time_per_meter.",
        range=(0.05, 120.0),
    )
    time_per_meter: float = param(
        0.0,
        "Time limit growth with the goal's distance [s/m]: limit = max_time + time_per_meter "
        "x distance (the study profile: 3 s + 20 s/m, 12 s at 45 cm; 0: max_time for all).",
        range=(0.0, 1000.0),
    )
    replan_every: int = param(
        2, "Frames between re-plans (2 at 20 fps: 10 Hz); <= train.future.", range=(1, 256)
    )
    temperature: float = param(
        0.0,
        "Scale of DexMove-Policy's initial sampler noise (0: the flow's deterministic, "
        "mode-seeking sample; 1: the trained prior).",
        range=(0.0, 10.0),
    )
    cloud_noise: float = param(
        0.002,
        "The learned placement's observed cloud: points sampled on the object's visual mesh, "
        "each displaced by Gaussian noise of this std per coordinate [m] (never the collision "
        "hulls' vertices).",
        range=(0.0, 0.05),
    )
    contact_temperature: float = param(
        1.0,
        "The learned placement's sampler noise scale of the contact-building policy (1: its "
        "trained prior; 0: the flow's deterministic sample from the prior's mean).",
        range=(0.0, 10.0),
    )
    contact_samples: int = param(
        1,
        "The learned placement: samples of the contact-building policy, of which the one its "
        "own learned score ranks highest is used (1: one sample as drawn; more needs a policy "
        "trained with train.contact.score_weight > 0). Nothing is checked against the object.",
        range=(1, 256),
    )
    settle_time: float = param(0.1, "Hold time after placing the hand [s].", range=(0.0, 5.0))
    contact_candidates: int = param(
        16,
        "closed_loop+refine: hand placements sampled by the contact policy; the best is used (the "
        "learned methods take one sample).",
        range=(1, 1024),
    )
    penetration_limit: float = param(
        0.005,
        "closed_loop+refine: a placement may penetrate object or table, or one hand geom another, "
        "by at most [m].",
        range=(0.0, 0.1),
    )
    penetration_step: float = param(
        0.0,
        "closed_loop+refine: rank placements by penetration, rounded to steps of this size [m], "
        "before the number of touching fingertips (0: touching fingertips first).",
        range=(0.0, 0.1),
    )
    project_pads: bool = param(
        True,
        "closed_loop+refine: post-process the contact policy's placements: project the pads meant "
        "to touch onto the object's surface with the contacts IK (false: the sampled placements as"
        " they are).",
    )
    fit_pinch: bool = param(
        True,
        "closed_loop+refine: post-process the contact policy's placements: also refit each into a "
        "thumb-versus-fingers pinch of the object's surface (stages.relocation.pinch); pinches "
        "that can make the goal's turn win the selection (false: pad projection only).",
    )
    pinch_standoff: float = param(
        0.003,
        "closed_loop+refine: distance of the pinch fitter's pad targets outside the surface [m] "
        "(the squeeze closes it).",
        range=(0.0, 0.02),
    )
    pinch_fingers: int = param(
        2,
        "closed_loop+refine: fingers the pinch fitter puts on the far wall against the thumb (the "
        "sample's nearest to the surface).",
        range=(1, 4),
    )
    rim_clearance: float = param(
        0.01,
        "closed_loop+refine: pinch placements whose pinching pads are at least this far below the "
        "object's top (its cloud's highest point) beat pinches nearer the rim, which push on the "
        "edge and tip the object [m] (0: no such criterion).",
        range=(0.0, 0.1),
    )
    close_frames: int = param(
        4,
        "closed_loop+refine only: DexMove-Policy starts after the demonstrations' pinch "
        "closure: the fingers close close_squeeze past the placement over this many frames, "
        "the wrist held (0: the policy closes by itself, as every learned method does).",
        range=(0, 64),
    )
    close_squeeze: float = param(
        PINCH_SQUEEZE,
        "Finger closing of that closure past the placement [rad] (the demonstrations' "
        "stages.relocation.scripted.PINCH_SQUEEZE).",
        range=(0.0, 1.0),
    )
    command_history: bool = param(
        True,
        "DexMove's planners see the commanded hand states (the position targets; the "
        "training hand states are kinematic labels) instead of the measured, lagging ones.",
    )
    approach_travel: float = param(
        0.15,
        "closed_loop+refine: guarded approach after placement: the hand slides toward the object "
        "until a fingertip touches, at most this far [m] (0: use the sampled placement as is).",
        range=(0.0, 0.5),
    )
    heuristic_force: float = param(
        0.0,
        "Desired force proxy of the heuristic rule [m] (0: mean contact force of training).",
        range=(0.0, 0.1),
    )
    max_tilt: float = param(
        30.0, "A rollout fails once the object tilts more [deg].", range=(1.0, 90.0)
    )
    mcap_per_cell: int = param(
        1, "Rollouts per cell of friction A written as MCAP.", range=(0, 1000)
    )
    mcap_methods: tuple[str, ...] = param(
        ("closed_loop", "open_loop", "wrist_only"),
        "Methods whose rollouts get MCAP.",
        choices=METHODS,
    )
    mass_scales: tuple[float, ...] = param(
        (1.0, 3.0),
        "Object mass scales of the heavy condition: the evaluated object with its mass and "
        "inertia scaled (same geometry), run for heavy_methods on the grid's tasks (1: the "
        "grid itself; the per-object table shows a column per scale). Each > 0.",
        range=(0.0, 100.0),
    )
    heavy_methods: tuple[str, ...] = param(
        ("closed_loop", "no_shear", "heuristic_force"),
        "Methods run on the heavy objects (those of them in evaluate.methods; empty: none).",
        choices=METHODS,
    )
    heavy_episodes_per_cell: int = param(
        1,
        "Heavy rollouts per (yaw bin, friction) cell, method and scale: the grid's first "
        "episodes of the cell (<= episodes_per_cell).",
        range=(0, 100_000),
    )
    tactile_noise: tuple[float, ...] = param(
        (0.0, 0.05, 0.1, 0.2),
        "Tactile-noise levels sigma of the noise curve: Gaussian noise on the force proxies "
        "and the tactile field's depth and shear that the planner's history sees, sigma in "
        "units of each reading's training standard deviation (TaFo-Net's normalizers); run for "
        "noise_methods on the grid's tasks (0: the grid itself). Each >= 0.",
        range=(0.0, 10.0),
    )
    noise_methods: tuple[str, ...] = param(
        ("closed_loop",),
        "Methods run under tactile noise (those of them in evaluate.methods; each with a "
        "learned planner; empty: none).",
        choices=METHODS,
    )
    noise_episodes_per_cell: int = param(
        1,
        "Noisy rollouts per (yaw bin, friction) cell, method and sigma: the grid's first "
        "episodes of the cell (<= episodes_per_cell; the curve's sigma 0 point uses the same).",
        range=(0, 100_000),
    )

    def check(self) -> None:
        if not self.methods or len(set(self.methods)) != len(self.methods):
            raise ValueError(
                f"evaluate.methods must be distinct values of {METHODS}, got {self.methods}"
            )
        b = self.yaw_bins
        if len(b) < 2 or any(hi <= lo for lo, hi in zip(b[:-1], b[1:], strict=True)):
            raise ValueError(f"evaluate.yaw_bins={b} must be at least two increasing edges [deg]")
        lo, hi = self.goal_distance
        if lo > hi:
            raise ValueError(f"evaluate.goal_distance={(lo, hi)} must be (low, high), low <= high")
        d = self.distance_bins
        if len(d) < 2 or any(b <= a for a, b in zip(d[:-1], d[1:], strict=True)):
            raise ValueError(
                f"evaluate.distance_bins={d} must be at least two increasing edges [m]"
            )
        if not self.distance_bins_used:
            raise ValueError(
                f"evaluate.goal_distance={(lo, hi)} overlaps none of evaluate.distance_bins={d}"
            )
        self._check_conditions()

    def _check_conditions(self) -> None:
        for key, values, low in (
            ("mass_scales", self.mass_scales, "> 0"),
            ("tactile_noise", self.tactile_noise, ">= 0"),
        ):
            if len(set(values)) != len(values):
                raise ValueError(f"evaluate.{key}={values} must be distinct values {low}")
        bad = [s for s in self.mass_scales if not s > 0]
        if bad:
            raise ValueError(f"evaluate.mass_scales: {bad[0]} is not valid; each scale must be > 0")
        for key in ("heavy_methods", "noise_methods"):
            methods = getattr(self, key)
            if len(set(methods)) != len(methods):
                raise ValueError(f"evaluate.{key}={methods} must be distinct methods")
            n = getattr(self, key.replace("methods", "episodes_per_cell"))
            if n > self.episodes_per_cell:
                raise ValueError(
                    f"evaluate.{key.replace('methods', 'episodes_per_cell')}={n} exceeds "
                    f"evaluate.episodes_per_cell={self.episodes_per_cell} (condition rollouts "
                    "run the grid's tasks)"
                )
        blind = [m for m in self.noise_methods if SPECS[m].dexmove is None]
        if blind:
            raise ValueError(
                f"evaluate.noise_methods: {blind} have no learned planner that reads tactile "
                "input; valid: methods with DexMove-Policy"
            )

    @property
    def heavy_run(self) -> tuple[str, ...]:
        """The methods the heavy condition runs: heavy_methods that are evaluated."""
        return tuple(m for m in self.heavy_methods if m in self.methods)

    @property
    def noise_run(self) -> tuple[str, ...]:
        """The methods the tactile-noise condition runs: noise_methods that are evaluated."""
        return tuple(m for m in self.noise_methods if m in self.methods)

    @property
    def n_bins(self) -> int:
        """Number of yaw bins."""
        return len(self.yaw_bins) - 1

    @property
    def distance_bins_used(self) -> tuple[int, ...]:
        """The distance bins that overlap goal_distance (where goals are drawn)."""
        lo, hi = self.goal_distance
        d = self.distance_bins
        return tuple(
            i
            for i in range(len(d) - 1)
            if min(hi, d[i + 1]) > max(lo, d[i]) or (lo == hi and d[i] <= lo <= d[i + 1])
        )

    def distance_range(self, i: int) -> tuple[float, float]:
        """Distance bin ``i``'s overlap with goal_distance [m]."""
        lo, hi = self.goal_distance
        return max(lo, self.distance_bins[i]), min(hi, self.distance_bins[i + 1])

    def time_limit(self, distance: float) -> float:
        """The rollout time limit for a goal ``distance`` [m] away [s]."""
        return self.max_time + self.time_per_meter * float(distance)

    def task_spec(self) -> TaskSpec:
        """The relocation task these params define (for :mod:`stages.relocation.harness`)."""
        return TaskSpec(
            yaw_bins=self.yaw_bins,
            goal_distance=self.goal_distance,
            success_position=self.success_position,
            success_yaw=self.success_yaw,
            settle_time=self.settle_time,
            max_time=self.max_time,
            max_tilt=self.max_tilt,
            replan_every=self.replan_every,
        )
