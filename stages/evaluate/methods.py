"""What each evaluated method is: its placement, its planner, the models and inputs it uses.

One table (:data:`SPECS`) is the single source: the stage builds a rollout's placement and
planner from a method's :class:`MethodSpec`, ``required_models`` reads the models from it, the
report's footnote (:func:`method_notes`) discloses it, and the tests check that every method
maps to the model and inputs its name says.

Placements (:data:`PLACEMENTS`):

- ``learned``: the paper's contact-building policy alone: one sample from the *observed* cloud
  (points drawn on the object's visual mesh with ``evaluate.cloud_noise``,
  :func:`observed_cloud`) and the goal; nothing projected, refitted, approached or backed
  off, nothing checked against the object (``evaluate.contact_samples`` > 1 keeps the best of
  several samples by the policy's own learned score, :meth:`ContactPolicy.sample_best`);
- ``refined``: the earlier pipeline, a disclosed variant: ``contact_candidates`` samples from
  the collision hulls' vertices, projected onto the exact mesh, refitted into pinches, ranked
  by MuJoCo checks against the true object, approached (``stages.evaluate.policies.place_hand``);
- ``expert``: the scripted expert's privileged placement (a diagnostic): ``oracle_placement``
  with closed_loop's planner, and :data:`ORACLE_ABLATIONS`, each ablation's planner from it
  (where the learned placement does not decide the rollout, the planners can be compared).

Every learned method plans with DexMove-Policy from its first frame (the policy closes the
fingers itself); only ``closed_loop+refine`` runs the scripted closure first (``close_frames``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from stages.relocation.task import EvaluationError

__all__ = [
    "DEFAULT_METHODS",
    "METHODS",
    "ORACLE_ABLATIONS",
    "PLACEMENTS",
    "SPECS",
    "MethodSpec",
    "method_notes",
    "observed_cloud",
    "required_models",
    "spec",
]

PLACEMENTS = ("learned", "refined", "expert")


@dataclass(frozen=True)
class MethodSpec:
    """One evaluated method.

    Attributes:
        placement: how the hand is placed (:data:`PLACEMENTS`).
        dexmove: DexMove-Policy's model name (None: no learned planner, the scripted one).
        tafonet: TaFo-Net's model name giving the desired forces (None: none; the
            ``heuristic`` rule, or a policy trained without desired forces).
        heuristic: desired force = a constant on every finger in contact (the paper's "add
            force upon slip" baseline) instead of TaFo-Net.
        lock_fingers: finger joints held at the placement (the wrist only moves).
        open_loop: DexMove-Policy planned once at the start, on its own imagined history,
            and executed without feedback (:class:`stages.evaluate.open_loop.OpenLoopPlan`).
        scripted_closure: the demonstrations' pinch closure runs first (``close_frames``).
        note: one line for the report's footnote.
    """

    placement: str
    dexmove: str | None = "dexmove"
    tafonet: str | None = "tafonet"
    heuristic: bool = False
    lock_fingers: bool = False
    open_loop: bool = False
    scripted_closure: bool = False
    note: str = ""

    @property
    def models(self) -> tuple[str, ...]:
        """The trained models it needs (the contact policy for a learned or refined
        placement)."""
        out = ("contact",) if self.placement != "expert" else ()
        return out + tuple(m for m in (self.dexmove, self.tafonet) if m)


SPECS: dict[str, MethodSpec] = {
    "closed_loop": MethodSpec(
        "learned",
        note="the paper's chain: learned placement (one sample; with evaluate.contact_samples "
        "> 1 the best of that many by the contact policy's own learned score), TaFo-Net, "
        "DexMove-Policy",
    ),
    "closed_loop+refine": MethodSpec(
        "refined",
        scripted_closure=True,
        note="disclosed variant, not the headline: privileged placement post-processing "
        "(best of contact_candidates by MuJoCo checks, exact-mesh pad projection, pinch "
        "refit, approach) and a scripted closure",
    ),
    "open_loop": MethodSpec(
        "learned", open_loop=True, note="DexMove-Policy planned once at the start, no feedback"
    ),
    "wrist_only": MethodSpec(
        "learned", lock_fingers=True, note="fingers locked at the learned placement"
    ),
    "no_cross_finger": MethodSpec(
        "learned", tafonet="tafonet_no_cross", note="TaFo-Net without cross-finger attention"
    ),
    "no_shear": MethodSpec("learned", tafonet="tafonet_no_shear", note="TaFo-Net without shear"),
    "heuristic_force": MethodSpec(
        "learned", tafonet=None, heuristic=True, note="constant force on touching fingers"
    ),
    "no_desired_force": MethodSpec(
        "learned",
        dexmove="dexmove_no_force",
        tafonet=None,
        note="DexMove-Policy trained and run without desired forces",
    ),
    "no_tactile": MethodSpec(
        "learned",
        dexmove="dexmove_no_tactile",
        tafonet=None,
        note="DexMove-Policy trained and run without tactile input (no contacts, forces or "
        "desired forces)",
    ),
    "oracle_placement": MethodSpec(
        "expert", note="closed_loop's planner from the expert's privileged placement"
    ),
    "scripted": MethodSpec(
        "expert", dexmove=None, tafonet=None, note="privileged scripted controller"
    ),
    # diagnostics, never headline rows: the planner's ablations from the expert's placement,
    # where the learned placement does not decide the rollout (docs/experiments.md)
    "oracle_no_cross_finger": MethodSpec(
        "expert",
        tafonet="tafonet_no_cross",
        note="diagnostic: no_cross_finger's planner from the expert's privileged placement",
    ),
    "oracle_no_shear": MethodSpec(
        "expert",
        tafonet="tafonet_no_shear",
        note="diagnostic: no_shear's planner from the expert's privileged placement",
    ),
    "oracle_heuristic_force": MethodSpec(
        "expert",
        tafonet=None,
        heuristic=True,
        note="diagnostic: heuristic_force's planner from the expert's privileged placement",
    ),
    "oracle_no_desired_force": MethodSpec(
        "expert",
        dexmove="dexmove_no_force",
        tafonet=None,
        note="diagnostic: no_desired_force's planner from the expert's privileged placement",
    ),
    "oracle_no_tactile": MethodSpec(
        "expert",
        dexmove="dexmove_no_tactile",
        tafonet=None,
        note="diagnostic: no_tactile's planner from the expert's privileged placement",
    ),
}
"""Every method (table order)."""

METHODS = tuple(SPECS)
"""Every valid method name."""

ORACLE_ABLATIONS = (
    "oracle_no_cross_finger",
    "oracle_no_shear",
    "oracle_heuristic_force",
    "oracle_no_desired_force",
    "oracle_no_tactile",
)
"""Diagnostics: each learned ablation's planner from the expert's placement (compared with
``oracle_placement``); no profile evaluates them by default."""

DEFAULT_METHODS = tuple(
    m for m in METHODS if m not in ("no_desired_force", "no_tactile", *ORACLE_ABLATIONS)
)
"""The methods whose models the default train.models trains (no diagnostics)."""


def spec(method: str) -> MethodSpec:
    """The :class:`MethodSpec` of ``method``.

    Raises:
        EvaluationError: an unknown method.
    """
    if method not in SPECS:
        raise EvaluationError(f"unknown method {method!r}; valid methods: {list(METHODS)}")
    return SPECS[method]


def required_models(methods: Sequence[str]) -> list[str]:
    """Model names the methods need, in first-use order."""
    out: list[str] = []
    for m in methods:
        out += [x for x in spec(m).models if x not in out]
    return out


def method_notes(methods: Sequence[str]) -> dict[str, str]:
    """Method -> its placement and planner in words (the report's disclosure)."""
    return {m: f"{spec(m).placement} placement; {spec(m).note}" for m in methods}


def observed_cloud(
    visual_obj: Path,
    n_points: int,
    rest_pose: np.ndarray,
    table_height: float,
    noise: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """An observed point cloud of the object at ``rest_pose``, table frame [m].  # (P, 3)

    ``n_points`` points drawn uniformly (by area) on the *visual* mesh's surface, never the
    collision hulls' vertices the privileged steps use, each displaced by isotropic Gaussian
    noise of ``noise`` [m] per coordinate (a depth camera's), from ``rng``: the train stage's
    :func:`~stages.train.clouds.observed_cloud`, so the contact policy can be trained on the
    clouds it is evaluated on (``train.contact.cloud``).
    """
    from stages.train import reader as train_reader  # trimesh: not when the config imports us

    try:
        return train_reader.observed_cloud(
            visual_obj, n_points, rest_pose, table_height, noise, rng
        )
    except train_reader.CloudError as exc:
        raise EvaluationError(str(exc)) from None
