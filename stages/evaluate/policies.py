"""How the evaluated methods place the hand, and the scripted closure of the refined variant.

:data:`stages.evaluate.methods.SPECS` says which method uses which placement and planner.
:func:`learned_placement` is the paper's contact-building step: one sample of the contact
policy from the observed cloud and the goal, used as it is. :func:`place_hand` is the
disclosed ``closed_loop+refine`` variant's privileged placement (best of several samples by
MuJoCo checks against the true object, exact-mesh pad projection, pinch refit, approach), and
:class:`CloseFirst` its scripted pinch closure before DexMove-Policy takes over.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from stages.evaluate.methods import required_models
from stages.policies import ContactPolicy
from stages.relocation.carry import CarryPlanner, wrist_turn_feasible
from stages.relocation.harness import Chunk, Planner, Simulation
from stages.relocation.pinch import PinchFitter
from stages.relocation.placement import PadProjector
from stages.sim.scene import Scene

__all__ = [
    "CloseFirst",
    "PlacementSearch",
    "learned_placement",
    "place_hand",
    "placement_rank",
    "required_models",
]


def learned_placement(
    policy: ContactPolicy,
    points: np.ndarray,
    goal_rel: np.ndarray,
    generator: torch.Generator,
    temperature: float = 1.0,
    samples: int = 1,
) -> np.ndarray:
    """The contact-building policy's placement (wrist 6 + joints) for the observed cloud
    ``points`` (table frame [m], (P, 3)) and the goal relative to the object's start
    ``goal_rel`` (x, y [m], yaw [rad]): one sample, used as it is (no projection, refit,
    MuJoCo ranking, approach or retreat), or with ``samples`` > 1 the one of that many that
    the policy's own learned score ranks highest (:meth:`ContactPolicy.sample_best`);
    ``temperature`` scales the sampler's noise.  # (6 + J,)"""
    batch = {
        "points": torch.as_tensor(np.asarray(points, np.float32)[None]),
        "goal": torch.as_tensor(np.asarray(goal_rel, np.float32)[None]),
    }
    hand = policy.sample_best(batch, samples, generator=generator, temperature=temperature)
    return hand.numpy().astype(np.float64)[0]


class CloseFirst:
    """The pinch closure of DexMove's demonstrations, then the method's planner.

    The demonstrations (:class:`~stages.relocation.carry.CarryPlanner`) open with
    ``close_frames`` frames in which the fingers close ``squeeze`` [rad] past the placement,
    each along its own curl, while the wrist holds still; only then does the wrist move. The
    learned policy imitates that phase poorly (likely because its training data also holds the
    synthesized pushes, whose wrist moves from the first frame): its first chunks move the
    wrist 5-13 mm while the fingers are still closing, and a tall object tips before the
    squeeze holds it.
    This runs those frames exactly, then hands over; the planner's commanded history
    (``chunks``, DexMove's ``command_history``) records them, so it sees the demonstrations'
    own history at the hand-over frame.

    Args:
        planner: the method's planner.
        scene: the evaluation scene.
        hand: the placement (wrist 6 + joints).  # (6 + J,)
        fps: control rate [Hz].
        frames: frames per re-plan (the harness's ``replan_every``).
        squeeze: finger closing past the placement [rad].
        close_frames: frames of the closure (0: the planner closes by itself).
    """

    def __init__(
        self,
        planner: Planner,
        scene: Scene,
        hand: np.ndarray,
        fps: float,
        frames: int,
        squeeze: float,
        close_frames: int,
    ):
        self.planner = planner
        self.left = int(close_frames)
        self.closing = CarryPlanner(scene, hand, fps, frames, squeeze, max(1, self.left))

    def __call__(self, history: list[dict[str, np.ndarray]], goal: np.ndarray) -> Chunk:
        if self.left <= 0:
            return self.planner(history, goal)
        chunk = self.closing(history, goal)
        n = min(self.left, len(chunk.joints))
        chunk = Chunk(chunk.joints[:n], chunk.wrist[:n])
        self.left -= n
        record = getattr(self.planner, "chunks", None)
        if record is not None:
            record.append((len(history) - 1, chunk))
        return chunk


@dataclass(frozen=True)
class PlacementSearch:
    """How :func:`place_hand` samples, post-processes and ranks placements.

    Attributes:
        candidates: placements sampled from the contact policy.
        penetration_limit: deepest allowed hand penetration into object or table [m].
        approach_travel: most slide toward the object of a winner that is no pinch [m]
            (0: keep the placement).
        penetration_step: penetration ranked in steps of this size before touching fingertips
            [m] (0: not ranked so).
        rim_clearance: pinching pads at least this far below the top of the cloud rank higher
            [m] (0: not ranked so).
        projector: projects every sample's pads onto the object (None: not projected).
        fitter: refits every sample into a thumb-versus-fingers pinch (None: not refitted).
    """

    candidates: int
    penetration_limit: float
    approach_travel: float = 0.0
    penetration_step: float = 0.0
    rim_clearance: float = 0.0
    projector: PadProjector | None = None
    fitter: PinchFitter | None = None


def place_hand(
    policy: ContactPolicy,
    sim: Simulation,
    points: np.ndarray,
    goal_rel: np.ndarray,
    search: PlacementSearch,
    generator: torch.Generator,
) -> np.ndarray:
    """The best of ``search.candidates`` sampled placements (wrist 6 + joints), approached.  # (28,)

    With a ``projector`` every sample's pads are first projected onto the object by IK
    (:class:`~stages.relocation.placement.PadProjector`, the method's post-processing) and backed
    off until no hand link sinks deeper than ``penetration_limit``. With a ``fitter`` every
    sample is also refitted into a thumb-versus-fingers pinch
    (:class:`~stages.relocation.pinch.PinchFitter`) and backed off alike; both versions compete.
    Placements within ``penetration_limit`` (into the object, the table, or one finger into
    another: :meth:`Simulation.self_penetration`) beat deeper ones; then pinches (the fitter's
    kinematic check: thumb and a finger on the surface, opposed) whose wrist can make the turn
    the goal needs (:func:`~stages.relocation.carry.wrist_turn_feasible`) and whose fingers
    push within 45 deg of the goal direction (from the fingers toward the thumb, the carry of
    the demonstrations), then such pinches whose thumb pushes instead (within 45 deg of it,
    from the thumb toward the fingers: the demonstrator's own choice,
    :func:`~stages.relocation.carry.grasp_placement`, when the wrist hinges cannot make the
    turn with the fingers behind); then (with a ``rim_clearance`` > 0) pinches whose pinching
    pads are at least that far below the top of the object's cloud (a pinch at the rim pushes
    on the edge and tips the object); then those whose afforded push points within 45 deg of
    the goal direction (:meth:`Simulation.push_alignment`); then (with a ``penetration_step`` > 0)
    shallower ones, in steps of ``penetration_step`` [m]; then more touching fingertips, then
    better alignment, then a smaller fingertip-object gap, then less penetration
    (:func:`placement_rank`). The fitter also
    refits every sample turned about the object's vertical axis so that its fingers push along
    the goal direction, and so that its thumb does (:meth:`PinchFitter.aim`: the sample's pinch
    at another azimuth of the object; a wrist hinge limit may rule one of them out). A winner
    that is no pinch then slides toward the object until a fingertip touches
    (:meth:`Simulation.approach`, at most ``approach_travel`` [m]; 0 keeps the placement).

    Args:
        policy: the contact-building policy.
        sim: the evaluation simulation.
        points: the object's cloud, table frame [m].  # (P, 3)
        goal_rel: the goal relative to the object's start (x, y [m], yaw [rad]).  # (3,)
        search: the candidates, limits and post-processing (:class:`PlacementSearch`).
        generator: source of the policy's samples.
    """
    want = np.asarray(goal_rel[:2], dtype=np.float64)
    hands = _candidate_hands(policy, sim, points, goal_rel, search, generator)
    top = float(points[:, 2].max()) + sim.scene.table_top  # the cloud's top, world z [m]
    scores = [_score(sim, h, want, float(goal_rel[2]), top, search) for h in hands]
    k = max(range(len(hands)), key=lambda i: scores[i])
    if scores[k][1]:
        return hands[k]
    return sim.approach(hands[k], search.approach_travel, search.penetration_limit)


def _candidate_hands(
    policy: ContactPolicy,
    sim: Simulation,
    points: np.ndarray,
    goal_rel: np.ndarray,
    search: PlacementSearch,
    generator: torch.Generator,
) -> np.ndarray:
    """The sampled placements after the search's post-processing: the fitter's pinches (of
    the samples as drawn and aimed both ways along the goal) first, then the (projected)
    samples.  # (n, 6 + J)"""
    n, limit, projector, fitter = (
        search.candidates,
        search.penetration_limit,
        search.projector,
        search.fitter,
    )
    batch = {
        "points": torch.as_tensor(np.repeat(points[None], n, axis=0)),
        "goal": torch.as_tensor(np.repeat(goal_rel[None], n, axis=0), dtype=torch.float32),
    }
    raw = policy.sample(batch, generator=generator).numpy().astype(np.float64)
    hands = raw
    if projector is not None:
        hands = projector.project(raw).hands
        hands = np.stack([sim.retreat(h, limit) for h in hands])
    want = np.asarray(goal_rel[:2], dtype=np.float64)
    if fitter is not None:
        aimed = [raw]
        if np.any(want):
            aimed += [fitter.aim(raw, want), fitter.aim(raw, want, flip=True)]
        fitted = fitter.fit(np.concatenate(aimed))
        retreated = np.stack([sim.retreat(h, limit) for h in fitted])
        hands = np.concatenate([retreated, hands])
    return hands


def _score(
    sim: Simulation,
    hand: np.ndarray,
    want: np.ndarray,
    turn: float,
    top: float,
    search: PlacementSearch,
) -> tuple:
    """:func:`placement_rank` of one candidate ``hand`` for the planar goal direction ``want``
    and yaw change ``turn`` [rad], the cloud's top at world z ``top`` [m]."""
    fitter, rim = search.fitter, search.rim_clearance
    touching, pen = sim.check_placement(hand)
    pen = max(pen, sim.self_penetration(hand))  # fingers inside each other are no placement
    cos = sim.push_alignment(hand, want) if np.any(want) else 1.0
    gap = sim.placement_gap(hand)
    pinch = _carry_ready(fitter, hand, want, turn) if fitter is not None else 0
    clear = not pinch or rim <= 0 or _rim_clear(fitter, hand, top, rim)
    return placement_rank(
        pen, search.penetration_limit, search.penetration_step, pinch, cos, touching, gap, clear
    )


def placement_rank(
    penetration: float,
    limit: float,
    step: float,
    pinch: int,
    alignment: float,
    touching: int,
    gap: float,
    clear: bool = True,
) -> tuple:
    """The sort key of a candidate placement in :func:`place_hand` (larger is better).

    Args:
        penetration: deepest hand penetration into object or table [m].
        limit: the penetration limit [m].
        step: penetration ranked, rounded to steps of this size, before ``touching`` [m]
            (0: not ranked so).
        pinch: its carry-ready pinch grade (:func:`_carry_ready`): 2 fingers push, 1 the
            thumb pushes, 0 (or False) no carry-ready pinch.
        alignment: cosine of its afforded push with the goal direction.
        touching: touching fingertips.
        gap: smallest fingertip-object distance [m].
        clear: whether its pinching pads keep the rim clearance (:func:`_rim_clear`).
    """
    depth = -round(penetration / step) if step > 0 else 0
    return (
        penetration <= limit,
        pinch,
        clear,
        alignment >= 0.7,
        depth,
        touching,
        round(alignment, 1),
        -gap,
        -penetration,
    )


def _rim_clear(fitter: PinchFitter, hand: np.ndarray, top: float, clearance: float) -> bool:
    """Whether every pad of ``hand`` on the object is at least ``clearance`` [m] below the
    object's top ``top`` (world z [m]): a pinch at the rim pushes on its edge and tips the
    object over."""
    pads = fitter.proj.pads(hand)
    on = np.insert(fitter.pinch_fingers(hand), fitter.thumb, True)  # the pinching ones + thumb
    return bool(np.all(pads[on, 2] <= top - clearance))


def _carry_ready(fitter: PinchFitter, hand: np.ndarray, want: np.ndarray, turn: float) -> int:
    """How ``hand`` can carry the object toward the planar direction ``want``: 2 if it pinches
    the object, its wrist can turn by ``turn`` [rad] and its fingers push within 45 deg of
    ``want`` (the fingers behind the object, the thumb in front); 1 if it is such a pinch
    whose thumb pushes instead (the reverse within 45 deg); 0 otherwise."""
    if not fitter.pinch(hand).ok or not wrist_turn_feasible(hand, turn):
        return 0
    if not np.any(want):
        return 2
    pads = fitter.proj.pads(hand)
    push = pads[fitter.thumb, :2] - pads[fitter.others, :2][fitter.pinch_fingers(hand)].mean(0)
    cos = float(push @ want) / max(float(np.linalg.norm(push) * np.linalg.norm(want)), 1e-12)
    return 2 if cos >= 0.7 else 1 if cos <= -0.7 else 0
