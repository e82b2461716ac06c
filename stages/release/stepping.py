"""How a release trial's steps run: the schedule of ctrl and pushes computed up front, the
early-stopped push check, and the two loops that apply them (steps in C wherever the check has
nothing to look at, or one step at a time with a per-step callback), bit for bit the same.
"""

from __future__ import annotations

from collections.abc import Callable
from itertools import chain
from typing import NamedTuple

import mujoco
import numpy as np
from mujoco import rollout

from stages.held.fingers import FingerMap
from stages.release.config import TrialParams
from stages.sim.scene import Scene

__all__ = ["PushCheck", "Schedule", "run_fast", "run_stepwise", "schedule", "step_inputs"]


class Schedule(NamedTuple):
    """Everything a trial's loop applies, computed up front."""

    inputs: np.ndarray  # (steps, nu + nbody * 6): each step's ctrl, then its applied forces
    pushes: list[np.ndarray]  # the push of each disturbance interval [N]
    every: int  # steps per disturbance interval
    late: int  # first step of the clean window
    settle: int  # settle steps after the horizon


def schedule(
    scene: Scene,
    data: mujoco.MjData,
    reference: np.ndarray,
    goal: np.ndarray,
    params: TrialParams,
    rng: np.random.Generator,
) -> Schedule:
    """The pushes (drawn in the order the steps need them) and the ctrl of every step
    (smoothstep from ``reference`` to ``goal``) of a trial starting from ``data``."""
    model = scene.model
    dt = model.opt.timestep
    steps = max(1, int(round(params.horizon_seconds / dt)))
    every = max(1, int(round(params.disturbance_interval / dt)))
    body = scene.object_body_id
    weight = float(model.body_subtreemass[body]) * float(np.linalg.norm(model.opt.gravity))
    window = max(1, int(round(params.clean_window * steps)))
    pushes = []
    for _ in range(0, steps, every):
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        pushes.append(params.disturbance_scale * weight * rng.uniform() * direction)
    s = np.arange(1, steps + 1) / steps
    s = s * s * (3.0 - 2.0 * s)
    # one (steps, nu + nbody * 6) array of every step's ctrl and applied forces: the layout
    # mujoco.rollout reads (mjSTATE_CTRL then mjSTATE_XFRC_APPLIED), ctrl and xfrc views of it
    nu = int(model.nu)
    inputs = np.empty((steps, nu + data.xfrc_applied.size))
    ctrl = inputs[:, :nu]
    xfrc = inputs[:, nu:].reshape(steps, *data.xfrc_applied.shape)
    ctrl[:] = data.ctrl
    ctrl[:, scene.actuator_ids] = scene.action_ctrl(reference + s[:, None] * (goal - reference))
    xfrc[:] = data.xfrc_applied
    xfrc[:, body, :3] = np.repeat(np.array(pushes), every, axis=0)[:steps]
    settle = int(round(params.settle_seconds / dt))
    return Schedule(inputs, pushes, every, steps - window, settle)


def run_stepwise(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    plan: Schedule,
    body: int,
    check: PushCheck,
    on_step: Callable[[mujoco.MjData], None],
) -> None:
    """The horizon and the settle time of a trial (:func:`stages.release.trials.run_trial`),
    one ``mj_step`` at a time with ``on_step`` after each."""
    ctrl = plan.inputs[:, : int(model.nu)]
    ctrl_now, xfrc_now = data.ctrl, data.xfrc_applied  # views into data
    for k in range(len(plan.inputs)):
        if k % plan.every == 0:
            xfrc_now[body, :3] = plan.pushes[k // plan.every]
        ctrl_now[:] = ctrl[k]
        mujoco.mj_step(model, data)
        on_step(data)
        if k >= plan.late and check.open:
            check(data)
    data.xfrc_applied[body] = 0.0
    for _ in range(plan.settle):
        mujoco.mj_step(model, data)
        on_step(data)
        if check.open:
            check(data)


def run_fast(
    model: mujoco.MjModel, data: mujoco.MjData, plan: Schedule, body: int, check: PushCheck
) -> None:
    """The horizon and the settle time of a trial without ``on_step``: the same ``mj_step``
    calls with the same inputs as :func:`run_stepwise`, in C (``mujoco.rollout``) wherever the
    push check has nothing to look at (before the late window, and once the check is closed)."""
    inputs, pushes, every, late, settle = plan
    steps, nu = len(inputs), int(model.nu)
    ctrl = inputs[:, :nu]
    k = 0
    if check.open and late > 0:
        step_inputs(model, data, inputs[:late])
        k = late
    ctrl_now, xfrc_now, step = data.ctrl, data.xfrc_applied, mujoco.mj_step
    while k < steps and check.open:  # the late window: the check looks at every step
        if k % every == 0:
            xfrc_now[body, :3] = pushes[k // every]
        ctrl_now[:] = ctrl[k]
        step(model, data)
        check(data)
        k += 1
    if k < steps:
        step_inputs(model, data, inputs[k:])
    xfrc_now[body] = 0.0
    while settle > 0 and check.open:
        step(model, data)
        check(data)
        settle -= 1
    if settle > 0:
        step(model, data, settle)  # the same steps, in C


def step_inputs(model: mujoco.MjModel, data: mujoco.MjData, inputs: np.ndarray) -> None:
    """Step ``data`` once per row of ``inputs`` (n, nu + nbody * 6), each step with its row
    as ``data.ctrl`` then ``data.xfrc_applied`` (flattened), in C (``mujoco.rollout``: the same
    ``mj_step`` calls a Python loop makes, bit for bit); ``data`` ends in the last step's state.
    """
    full = mujoco.mjtState.mjSTATE_FULLPHYSICS
    x0 = np.empty(mujoco.mj_stateSize(model, full))
    mujoco.mj_getState(model, data, x0, full)
    rollout.rollout(
        model,
        data,
        x0[None],
        inputs[None],
        control_spec=_INPUTS,
        initial_warmstart=data.qacc_warmstart[None].copy(),
    )


_INPUTS = int(mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_XFRC_APPLIED)


class PushCheck:
    """Whether a released finger pushed on the object: at some checked step its total normal
    force on the object (summed over its contacts in contact order, as
    :func:`stages.held.fingers.finger_forces` sums it) was not below ``threshold``.

    ``open`` is False once the answer is known (a push seen, or no finger released).
    """

    def __init__(self, scene: Scene, fmap: FingerMap, released: np.ndarray, threshold: float):
        self.model = scene.model
        fingers = set(np.flatnonzero(released).tolist())
        self.threshold = threshold
        # a released finger off the object has force 0, which must be below the threshold too
        self.pushed = bool(fingers) and not 0.0 < threshold
        self.open = bool(fingers) and not self.pushed
        self.wrench = np.zeros(6)
        # (geom, geom) pair (coded a * ngeom + b, either order) of the object and a released
        # finger -> that finger (plain Python: per step this beats small-array numpy calls)
        self.ngeom = ng = int(self.model.ngeom)
        finger_of = fmap.geom_finger.tolist()
        self.pair_finger = {}
        for o in np.flatnonzero(fmap.object_geom).tolist():
            for g, f in enumerate(finger_of):
                if f in fingers:
                    self.pair_finger[o * ng + g] = f
                    self.pair_finger[g * ng + o] = f
        # the released fingers' geoms: a step whose contacts name none of them has no pair
        self.released_geoms = frozenset(g for g, f in enumerate(finger_of) if f in fingers)

    def __call__(self, data: mujoco.MjData) -> None:
        if data.ncon == 0:
            return
        con = data.contact
        pairs = con.geom.tolist()
        if self.released_geoms.isdisjoint(chain.from_iterable(pairs)):
            return
        pair_finger, ng = self.pair_finger, self.ngeom
        sums: dict[int, float] = {}
        adr = None
        for i, (a, b) in enumerate(pairs):
            f = pair_finger.get(a * ng + b)
            if f is None:
                continue
            if adr is None:
                adr = con.efc_address.tolist()
            if adr[i] < 0:
                continue
            mujoco.mj_contactForce(self.model, data, i, self.wrench)
            sums[f] = sums.get(f, 0.0) + self.wrench[0]
        if any(not v < self.threshold for v in sums.values()):
            self.pushed, self.open = True, False
