"""Grasp-mode samples of a chunk, drawn lazily and fitted in shared batches.

A grasp sample (:mod:`stages.contacts.grasp`) draws up to ``tries`` start poses, each with one
to four IK fits, and walks its fits in a fixed order (every start pose's first fit in turn,
then the second ones: the key ``(rank, index)`` below) until one grasps. Drawing every start
pose and solving every fit up front, as the reference path (``eager``) does, costs most of a
sample's time although the first fit usually grasps. Here each sample is a generator that

- draws a start pose only when the fit order needs it: a fit is next in order once no start
  pose still to be drawn can have a fit that sorts before it, which holds when its rank is at
  most the smallest rank any start pose of the object can have (:func:`min_rank`); the
  generator's draws are the same as the eager ones, in the same order, since nothing else
  touches the sample's generator;
- asks for the fits it needs next (the next one, then 2, 4, ... ahead after a failure), which
  :func:`sample_grasps` solves for every sample of the chunk in one batched IK call (the
  batched solver's rows are bit for bit independent of their batch: tests/stages/ik/
  test_batch_independence.py).

A fit's closure runs on the per-finger models (:class:`stages.contacts.filters.FingerCloser`),
and the side and pad filters of a closed fit stop once it cannot grasp any more (the thumb and
enough fingers are needed; each filter only clears fingers): only the fit a sample ends with
needs them in full (:func:`_touching`).

So every sample is bit for bit the one the eager path returns (tests/stages/contacts/
test_grasp_sampler.py compares them).
"""

from __future__ import annotations

import heapq
import weakref
from collections.abc import Callable, Generator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from stages.contacts.filters import FingerCloser
from stages.contacts.grasp import (
    FLAT_STANDOFF,
    PINCH_FINGERS,
    PINCH_STANDOFF,
    PINCH_UP,
    PINCH_WIDTH,
    closed_pose,
    min_horizontal_width,
    rim_sites,
    squeezable,
)
from stages.contacts.grasp import STANDOFFS as GRASP_STANDOFFS
from stages.contacts.sample import Sample
from stages.contacts.sampling import (
    _CLEAR_MARGIN,
    _flat_axes,
    _grasp_start_pose,
    pad_frames,
)
from stages.contacts.solve import Solution, solve_grasp_fits

__all__ = ["min_rank", "sample_grasps"]

_AHEAD = 8  # most fits a sample asks for at once (after failures: 1, 2, 4, 8)
_WIDTH_MARGIN = 1e-6  # [m] float slack of the no-pinch bound

Request = list[tuple[Sample, bool]]  # (fit, thumb held) rows to solve


def min_rank(cfg, surface) -> int:
    """Smallest rank a fit of any start pose of this object can have (see the sampler's fit
    order): 0 where the thumb is held around round objects (``grasp_thumb_posture_weight``),
    else 1 where a pinch is possible, else 2. A pinch needs a site narrower than
    ``PINCH_WIDTH``: a rim site (always thinner than the hand) or an across site, whose width
    is at least the object's smallest horizontal width."""
    if cfg.grasp_thumb_posture_weight != cfg.thumb_posture_weight:
        return 0
    axes = _flat_axes(surface)
    if rim_sites(surface, axes) or min_horizontal_width(surface) < PINCH_WIDTH + _WIDTH_MARGIN:
        return 1
    return 2


def sample_grasps(
    cfg,
    mode: str,
    scene,
    surface,
    rngs: Sequence[np.random.Generator],
    blocked: Callable[[np.ndarray, np.ndarray], bool] | None,
    acceptor,
    tries: int = 16,
    eager: bool = False,
) -> list[Sample]:
    """Grasp samples, one per generator (see the module docstring).

    Args:
        cfg: the contacts config; ``mode`` ("grasp" or "hold") picks its sampling parameters.
        scene, surface, acceptor: the object scene, its surface queries and its checker.
        rngs: one generator per sample.
        blocked: ``blocked(wrist, q)`` is True for a plainly infeasible start pose.
        tries: most start poses per sample.
        eager: the reference path (every start pose drawn, every fit solved, per sample).
    """
    scfg = cfg.sampling(mode)
    rank0 = -1 if eager else min_rank(scfg, surface)
    ahead = 1 << 30 if eager else 1
    job = _GraspJob(scfg, scene, surface, acceptor, blocked, tries, rank0, ahead)
    gens = [_grasp_steps(job, rng) for rng in rngs]
    out: list[Sample | None] = [None] * len(gens)
    pending: dict[int, Request] = {}

    def advance(i: int, value) -> None:
        try:
            pending[i] = gens[i].send(value)
        except StopIteration as stop:
            out[i] = stop.value

    for i in range(len(gens)):
        advance(i, None)
        if eager:  # the reference: each sample solved alone, as it was
            while i in pending:
                advance(i, _solve(scfg, pending.pop(i)))
    while pending:
        items = sorted(pending.items())
        pending = {}
        sol, pads = _solve(scfg, [row for _, req in items for row in req])
        start = 0
        for i, req in items:
            part = Solution(*(field[start : start + len(req)] for field in sol))
            advance(i, (part, pads[start : start + len(req)]))
            start += len(req)
    return out  # type: ignore[return-value]


def _rows(request: Request) -> tuple[list[Sample], np.ndarray]:
    return [s for s, _ in request], np.array([h for _, h in request], dtype=bool)


def _solve(cfg, request: Request) -> tuple[Solution, np.ndarray]:
    """The fits' IK and their pads' centres there (world; a directly placed fit is filtered
    at its solution: :func:`_on_side`). Rows of both are bit for bit independent of their
    batch (the batched solver's and the batched kinematics' rows).  # (B,), (B, F, 3)"""
    sol = solve_grasp_fits(cfg, *_rows(request))
    return sol, pad_frames(cfg.hand, sol.wrist, sol.q)[0]


@dataclass(frozen=True)
class _GraspJob:
    """What the grasp samples of one :func:`sample_grasps` call share."""

    cfg: Any  # the mode's sampling config
    scene: Any
    surface: Any
    acceptor: Any
    blocked: Callable[[np.ndarray, np.ndarray], bool] | None
    tries: int  # most start poses per sample
    rank0: int  # smallest rank of any fit (:func:`min_rank`; -1: draw every start pose first)
    ahead: int  # fits asked for at first


_Fit = tuple[Sample, bool, bool]  # (fit, placed directly, thumb held)


def _grasp_steps(
    job: _GraspJob, rng: np.random.Generator
) -> Generator[Request, tuple[Solution, np.ndarray], Sample]:
    """One grasp sample: fit, close, keep what touches (see :mod:`stages.contacts.grasp`).

    Start poses that are no pinch have two fits: the pads placed on the surface by the IK and
    the curl closure (the placement first; on a round object the closure first unless
    ``grasp_place_first``). Around a round object both fits are first solved with the thumb
    held near neutral (``grasp_thumb_posture_weight``: a thumb left at its opposition limit
    cannot squeeze) and kept only if the grasp passes the acceptance check as it stands; then
    both again with the free thumb (a held thumb cannot reach across a wide object: it
    collides with the fingers or presses a pad too deep). Yields the fits to solve, receives
    their solutions, returns the sample.
    """
    cfg, scene, surface, acceptor = job.cfg, job.scene, job.surface, job.acceptor
    tries, rank0, ahead = job.tries, job.rank0, job.ahead
    thumb = scene.hand.thumb_index
    draw = _start_pose_drawer(job, rng)
    fits: list[_Fit] = []
    heap: list[tuple[int, int]] = []  # (rank, index) of the drawn fits not yet tried
    solved: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
    drawn = 0
    while True:
        # the next fit in order is known once no start pose still to draw can precede it
        while drawn < tries and (not heap or heap[0][0] > rank0):
            draw(drawn, fits, heap)
            drawn += 1
        if not heap:
            break
        k = heap[0][1]
        if k not in solved:
            known = [e for e in heap if (drawn == tries or e[0] <= rank0) and e[1] not in solved]
            want = [j for _, j in heapq.nsmallest(ahead, known)]
            sol, sol_pads = yield [(fits[j][0], fits[j][2]) for j in want]
            for row, j in enumerate(want):
                solved[j] = (sol.wrist[row], sol.q[row], sol_pads[row])
            ahead = min(2 * ahead, max(ahead, _AHEAD))
        heapq.heappop(heap)
        fit, direct, held = fits[k]
        wrist, q_fit, pads = solved.pop(k)
        placed, pinch = fit.contact, not fit.contact.all()
        if direct:
            # a pinch's or a flat face's pads go (almost) onto the surface by the IK itself:
            # closing along the curl from a standoff drives a fingertip's end into the table
            # beside a thin object, and onto a flat face the pad's tip edge touches first
            q, reach, on_tip = q_fit.copy(), np.zeros(len(placed)), placed.copy()
        else:
            # then every placed finger closes along its curl until it first touches
            q, reach, on_tip = _close(scene, acceptor, wrist, q_fit, placed)
            pads = None  # the closed pads are elsewhere
        need = max(cfg.grasp_fingers[0], PINCH_FINGERS if pinch else 1)
        touched = on_tip  # before the side and pad filters (which only clear fingers)
        on_tip = _touching(cfg, scene, surface, acceptor, wrist, q, touched, pinch, need, pads)
        if on_tip is not None:
            sample = _grasp_sample(cfg, scene, acceptor, wrist, q, q_fit, reach, on_tip)
            if not held:
                return sample
            # a held thumb that cannot reach (a wide object) collides with the fingers left
            # fitted, or presses a pad too deep: the free thumb's fits follow
            check = acceptor.check("grasp", sample.wrist, sample.q, sample.contact, sample.normal)
            if check[0] is None:
                return sample
    # the last fit tried makes the sample: its fingers filtered in full
    on_tip = _touching(
        cfg, scene, surface, acceptor, wrist, q, touched, pinch, need, pads, full=True
    )
    if pinch:  # a thumb and one finger pinching a thin object pivot it out: no grasp
        on_tip[np.arange(len(on_tip)) != thumb] = False  # (rejected as no_opposition)
    return _grasp_sample(cfg, scene, acceptor, wrist, q, q_fit, reach, on_tip)


def _start_pose_drawer(
    job: _GraspJob, rng: np.random.Generator
) -> Callable[[int, list[_Fit], list[tuple[int, int]]], None]:
    """``draw(attempt, fits, heap)``: draws the sample's next start pose from ``rng`` and
    appends its fits, in their order, to ``fits`` and their (rank, index) to ``heap`` (none
    where ``blocked`` rules the pose out, except on the last attempt)."""
    cfg, scene, surface, blocked, tries = job.cfg, job.scene, job.surface, job.blocked, job.tries
    obj_pos = scene.object_rest_pose[:3]
    axes = _flat_axes(surface)
    open_q = scene.hand.pose_vector("open")
    held_thumb = cfg.grasp_thumb_posture_weight != cfg.thumb_posture_weight

    def draw(attempt: int, fits: list[_Fit], heap: list[tuple[int, int]]) -> None:
        wrist, q, placed, point, normal, flat = _grasp_start_pose(cfg, scene, surface, rng, axes)
        if attempt != tries - 1 and blocked is not None and blocked(wrist, open_q):
            return
        # the placed pads a few mm off the surface, facing it (the IK seed recipe)
        noise = rng.normal(0.0, cfg.grasp_noise_sigma, size=point.shape)
        pinch = not placed.all()
        # (standoff, placed directly): a pinch is placed; a flat face (and a round object
        # with grasp_place_first) is placed first and closed onto where that fails, a round
        # object otherwise the other way round
        curl = (GRASP_STANDOFFS[attempt % len(GRASP_STANDOFFS)], False)
        if pinch:
            order = [(PINCH_STANDOFF, True)]
        elif flat or cfg.grasp_place_first:
            order = [(FLAT_STANDOFF, True), curl]
        else:
            order = [curl, (FLAT_STANDOFF, True)]
        for held in (True, False) if held_thumb and not (pinch or flat) else (False,):
            for rank, (standoff, how) in enumerate(order, start=0 if held else len(order)):
                goal = point + standoff * normal + noise + obj_pos
                heapq.heappush(heap, (rank, len(fits)))
                fits.append((Sample(wrist, q, placed, goal, normal), how, held))

    return draw


_CLOSERS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _closer(scene, acceptor):
    """The acceptor's end of the closure path and its first-touch query (the fast
    :class:`stages.contacts.filters.FingerCloser`, or the acceptor's own on the reference path
    or where the per-finger models are not available), built once per acceptor."""
    if acceptor not in _CLOSERS:
        spec, m = scene.hand, scene.model
        closed = closed_pose(spec, m.jnt_range[[m.joint(j).id for j in spec.finger_joints]])
        closed.flags.writeable = False
        fast = not acceptor.reference and acceptor._finger_scenes is not None
        touch = FingerCloser(acceptor).first_touch if fast else acceptor.first_touch
        _CLOSERS[acceptor] = (closed, touch)
    return _CLOSERS[acceptor]


def _close(scene, acceptor, wrist, q, placed):
    """Close every placed finger from ``q`` until it touches (in finger order).

    Returns:
        Finger joints (J,), each finger's path fraction at the touch (F,) and whether the
        tip body touched first (F,).
    """
    spec = scene.hand
    n_f = len(spec.fingers)
    closed, first_touch = _closer(scene, acceptor)
    q = q.copy()
    reach = np.ones(n_f)
    on_tip = np.zeros(n_f, dtype=bool)
    for i in np.flatnonzero(placed):
        reach[i], on_tip[i] = first_touch(wrist, q, i, closed)
        idx = spec.finger_joint_indices(spec.fingers[i].name)
        q[idx] = q[idx] + reach[i] * (closed[idx] - q[idx])
    return q, reach, on_tip


def _touching(cfg, scene, surface, acceptor, wrist, q, touched, pinch, need, pads=None, full=False):
    """The fingers that touch on a squeezable wall inside their pad region (:func:`_on_side`,
    :meth:`stages.contacts.acceptance.Acceptor.on_pad`), of those that ``touched`` (F,).

    A grasp needs the thumb and at least ``need`` fingers; each filter only clears fingers, so
    once they cannot be met the rest is skipped and None returned (unless ``full``): the
    sample's result is the same, it only needs the full filtering of the fit it ends with.
    ``pads``: the pads' centres at (wrist, q) where already known (a direct fit's).
    """
    thumb = scene.hand.thumb_index

    def enough(t) -> bool:
        return bool(t[thumb]) and int(t.sum()) - 1 >= need

    if not (full or enough(touched)):
        return None
    # the thumb's pad first: it is what most fits fail on, and one pad query is cheaper than
    # the side filter's (the filters only clear fingers, so their order changes no result)
    acceptor.set(wrist, q)
    if not (full or acceptor.on_pad(thumb)):
        return None
    on_tip = touched & _on_side(cfg, scene, surface, wrist, q, pinch, pads)
    if not (full or enough(on_tip)):
        return None
    on_tip &= np.array([acceptor.on_pad(f) for f in range(len(on_tip))])
    return on_tip if full or enough(on_tip) else None


def _on_side(cfg, scene, surface, wrist, q, pinch: bool, pads=None) -> np.ndarray:
    """Whether each pad's nearest surface point is on a squeezable wall (a pinch: also the
    shoulders); ``pads``: the pads' centres at (wrist, q) where already known.  # (F,)"""
    if pads is None:
        pads = pad_frames(cfg.hand, wrist[None], q[None])[0][0]
    near = surface.nearest(pads - scene.object_rest_pose[:3])
    return squeezable(near.normal, PINCH_UP) if pinch else squeezable(near.normal)


def _grasp_sample(cfg, scene, acceptor, wrist, q, q_fit, reach, on_tip) -> Sample:
    """The closed hand as the grasp: the thumb and the fingers whose tips touched a side wall
    (at most ``grasp_fingers[1]``, the first to touch) contact; their targets are their pads'
    own centres (moved along the surface by the noise), so the IK keeps the closed pose. A
    placed finger that did not touch goes back to the fitted pose (pad about ``STANDOFF`` off,
    where the held_states stage wraps it on) or opens where that pose is not clear."""
    spec = scene.hand
    n_f = len(spec.fingers)
    thumb = spec.thumb_index
    q = q.copy()
    fingers = np.flatnonzero(on_tip & (np.arange(n_f) != thumb))
    fingers = fingers[np.argsort(reach[fingers], kind="stable")][: cfg.grasp_fingers[1]]
    contact = np.zeros(n_f, dtype=bool)
    contact[fingers] = True
    contact[thumb] = True
    for i in np.flatnonzero(~contact):
        idx = spec.finger_joint_indices(spec.fingers[i].name)
        q[idx] = q_fit[idx]
    acceptor.set(wrist, q)
    for i in np.flatnonzero(~contact):
        if acceptor.pad_distance(i)[0] < cfg.clearance + _CLEAR_MARGIN:
            idx = spec.finger_joint_indices(spec.fingers[i].name)
            q[idx] = spec.pose_vector("open")[idx]
    pads, pad_n = pad_frames(cfg.hand, wrist[None], q[None])
    facing = -pad_n[0]  # the alignment points stay where the pads face: the IK keeps the pose
    return Sample(wrist=wrist, q=q, contact=contact, target=pads[0], normal=facing)
