"""The evaluation conditions where force feedback should matter: heavy objects, tactile noise.

Besides the grid (:func:`stages.evaluate.tasks.plan_items`, mass 1, no noise) the stage runs
condition rollouts, appended after the grid's items:

- **heavy**: every ``evaluate.mass_scales`` value other than 1 for the ``heavy_methods``
  (those in ``evaluate.methods``): the evaluated object with its mass and its (principal)
  inertia scaled by the value, the same geometry, friction and rest pose
  (:func:`scale_object_mass`, on the compiled model);
- **tactile noise**: every ``evaluate.tactile_noise`` value sigma other than 0 for the
  ``noise_methods`` (those in ``evaluate.methods``): zero-mean Gaussian noise on the tactile
  readings the planner's history sees (:class:`NoisyTactile`), sigma in units of each
  reading's training standard deviation.

A condition rollout of cell (friction, yaw bin) and episode ``j`` runs the grid's task of that
cell and episode (its object, distance bin, goal, observed cloud and sampling generator), so
each condition is compared with the grid on the same tasks; ``*_episodes_per_cell`` of each
cell (the first ones) run. The value 1 (mass) and 0 (noise) are the grid's own rollouts.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import mujoco
import numpy as np

from stages.evaluate import tasks
from stages.evaluate.config import EvaluateConfig
from stages.evaluate.report import FRICTIONS
from stages.relocation.harness import Chunk, Planner
from stages.sim.scene import Scene
from stages.train.reader import stream_rng

__all__ = [
    "NOISE_CHANNELS",
    "NoisyTactile",
    "TactileScales",
    "condition_items",
    "condition_suffix",
    "is_condition",
    "noisy_planner",
    "scale_object_mass",
    "tactile_scales",
]

NOISE_CHANNELS = (0, 1, 2)
"""The tactile field's channels that get noise (depth, shear x, shear y); the contact flag
channel, like the ``observation.contact`` flags, is left as measured."""


def scale_object_mass(scene: Scene, scale: float) -> None:
    """Scale the object body's mass and principal inertia by ``scale`` in ``scene``'s compiled
    model (in place), then recompute the model's mass-derived constants (``mj_setConst``:
    subtree masses, inverse weights; and the statistics ``meanmass`` and ``meaninertia``, which
    it leaves, as the compiler computes them), so the model equals one compiled from an MJCF
    with that mass and inertia; geometry, centre of mass and everything else are unchanged.

    Raises:
        ValueError: a scale <= 0, or a scene without an object.
    """
    if not scale > 0:
        raise ValueError(f"evaluate.mass_scales: scale {scale} must be > 0")
    body = scene.object_body_id
    if body < 0:
        raise ValueError("the scene has no object body to scale")
    model = scene.model
    model.body_mass[body] *= scale
    model.body_inertia[body] *= scale
    data = mujoco.MjData(model)
    mujoco.mj_setConst(model, data)
    # the compiler's statistics that mj_setConst leaves: the mean body mass and the mean
    # diagonal of the joint-space inertia at qpos0 (the solver's tolerance scale)
    model.stat.meanmass = float(model.body_mass[1:].mean())
    mujoco.mj_resetData(model, data)
    mujoco.mj_forward(model, data)
    full = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, full)
    model.stat.meaninertia = float(np.diag(full).mean())


class TactileScales(NamedTuple):
    """The noise's unit per reading: its training standard deviation."""

    force: np.ndarray  # per finger, of observation.force [m]  # (F,)
    tactile: np.ndarray  # per noised channel (NOISE_CHANNELS), of observation.tactile [m]  # (3,)


def tactile_scales(tafonet: Any) -> TactileScales:
    """The standard deviations TaFo-Net's normalizers were fitted with on the training data
    (``force_norm``: the per-finger force proxy; ``tactile_norm``: per marker channel), the
    same unit for every method."""
    channels = list(tafonet.config.channels)
    missing = [c for c in NOISE_CHANNELS if c not in channels]
    if missing:
        raise ValueError(
            f"the tafonet model lacks tactile channels {missing}; the noise scale needs a "
            "TaFo-Net trained on every channel"
        )
    std = tafonet.tactile_norm.std.detach().cpu().numpy().astype(np.float64)
    force = tafonet.force_norm.std.detach().cpu().numpy().astype(np.float64)
    return TactileScales(force, std[[channels.index(c) for c in NOISE_CHANNELS]])


class NoisyTactile:
    """A planner that sees the tactile readings with Gaussian noise.

    Every frame of the history gets its noise once, when the planner first sees it, from
    ``rng`` in frame order (per frame: the force proxies, then the tactile field's noised
    channels), and keeps it: a re-plan sees the same noisy past. ``observation.force``
    (per finger) gets ``sigma * scales.force`` times a standard normal, channels
    :data:`NOISE_CHANNELS` of ``observation.tactile`` ``sigma * scales.tactile``; contact flags,
    hand and object readings pass unchanged, and the recorded rollout keeps the true readings.

    Args:
        planner: the method's planner (its whole stack: an open-loop plan or a scripted closure
            sees the noisy history too).
        sigma: the noise level, in units of the readings' training standard deviation (> 0).
        scales: those standard deviations (:func:`tactile_scales`).
        rng: the noise's generator (the task's ``evaluate.tactile_noise`` stream).
    """

    def __init__(
        self, planner: Planner, sigma: float, scales: TactileScales, rng: np.random.Generator
    ):
        self.planner, self.sigma, self.scales, self.rng = planner, float(sigma), scales, rng
        self.seen: list[dict[str, np.ndarray]] = []

    def _noisy(self, frame: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        out = dict(frame)
        force = np.asarray(frame["observation.force"], np.float64)
        z = self.rng.standard_normal(force.shape)
        out["observation.force"] = force + self.sigma * self.scales.force * z
        field = np.array(frame["observation.tactile"], np.float64)
        ch = list(NOISE_CHANNELS)
        z = self.rng.standard_normal((*field.shape[:-1], len(ch)))
        field[..., ch] += self.sigma * self.scales.tactile * z
        out["observation.tactile"] = field
        return out

    def __call__(self, history: list[dict[str, np.ndarray]], goal: np.ndarray) -> Chunk:
        for frame in history[len(self.seen) :]:
            self.seen.append(self._noisy(frame))
        return self.planner(self.seen[: len(history)], goal)


def noisy_planner(
    planner: Planner, item: tasks.Item, cfg: EvaluateConfig, models: dict[str, Any]
) -> Planner:
    """``planner`` as item ``item`` runs it: unchanged without noise (the grid's path, the
    very object), else wrapped in :class:`NoisyTactile` with the task's noise stream."""
    if item.tactile_noise == 0:
        return planner
    rng = stream_rng(cfg.seed, "evaluate.tactile_noise", item.task)
    return NoisyTactile(planner, item.tactile_noise, tactile_scales(models["tafonet"]), rng)


def condition_items(cfg: EvaluateConfig, objects: Sequence[str]) -> list[tasks.Item]:
    """The condition rollouts (module docstring): heavy, then noisy, each on the grid's tasks
    of the first ``*_episodes_per_cell`` episodes of every (friction, yaw bin) cell."""
    grid = {
        (it.method, it.friction, it.bin, it.episode): it
        for it in tasks.plan_items(cfg, objects)
        if it.method in set(cfg.heavy_run) | set(cfg.noise_run)
    }
    out: list[tasks.Item] = []
    runs = [(s, 0.0, cfg.heavy_run, cfg.heavy_episodes_per_cell) for s in cfg.mass_scales]
    runs += [(1.0, s, cfg.noise_run, cfg.noise_episodes_per_cell) for s in cfg.tactile_noise]
    for mass, sigma, methods, episodes in runs:
        if mass == 1.0 and sigma == 0.0:
            continue  # the grid's own rollouts
        for method in methods:
            for fric in FRICTIONS:
                for b in range(cfg.n_bins):
                    for j in range(episodes):
                        base = grid[(method, fric, b, j)]
                        out.append(base._replace(mass_scale=mass, tactile_noise=sigma))
    return out


def is_condition(record: dict[str, Any]) -> bool:
    """Whether a rollout record is a condition's (it has the condition fields)."""
    return "mass_scale" in record


def condition_suffix(item: tasks.Item) -> str:
    """The item id's suffix of a condition rollout (empty for the grid's)."""
    out = f"/mass{item.mass_scale:g}" if item.mass_scale != 1.0 else ""
    return out + (f"/noise{item.tactile_noise:g}" if item.tactile_noise != 0.0 else "")
