"""The measures of benchmarks/planner_inputs.py: how far DexMove-Policy's action chunk moves
when one input changes, relative to its spread across samples, and how far TaFo-Net variants'
desired forces lie from each other and from the measured history."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch

__all__ = [
    "DEXMOVE_KEYS",
    "TAFO_KEYS",
    "chunk_change",
    "chunks",
    "derangement",
    "force_persistence",
    "forecast_gaps",
    "forecasts",
    "paired_outcomes",
    "perturbations",
    "sensitivity",
]

DEXMOVE_KEYS = ("joints", "wrist", "object_pose", "contacts", "forces", "goal", "desired_forces")
TAFO_KEYS = ("tactile", "tafo_pose", "tafo_goal")


def derangement(n: int, rng: np.random.Generator) -> np.ndarray:
    """A permutation of ``range(n)`` without fixed points (n >= 2): sample i -> another one."""
    if n < 2:
        raise ValueError(f"a comparison across samples needs >= 2 samples, got {n}")
    perm = rng.permutation(n)
    fixed = np.flatnonzero(perm == np.arange(n))
    while len(fixed):  # a swap with any other index frees i and pins nobody else
        i = fixed[0]
        j = (i + 1) % n
        perm[i], perm[j] = perm[j], perm[i]
        fixed = np.flatnonzero(perm == np.arange(n))
    return perm


def chunks(
    dexmove: Any, inputs: Mapping[str, np.ndarray], temperature: float, seed: int
) -> np.ndarray:
    """DexMove-Policy's action chunks for every input row, as offsets from the last history
    state: joints [rad], wrist position [m], wrist angles [rad] (wrapped).  # (N, Tf, J + 6)

    The sampler's noise is one draw of ``seed`` for the whole batch, so two calls with the
    same seed and number of rows give every row the same noise."""
    batch = {k: torch.as_tensor(inputs[k]) for k in DEXMOVE_KEYS}
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        act = dexmove.sample(batch, generator=gen, temperature=temperature)
    joints = act.joints.numpy() - inputs["joints"][:, -1:, :]
    wrist = act.wrist.numpy() - inputs["wrist"][:, -1:, :]
    wrist[..., 3:] = np.angle(np.exp(1j * wrist[..., 3:]))
    return np.concatenate([joints, wrist], axis=-1).astype(np.float64)


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(x.reshape(len(x), -1) ** 2, axis=1))))


def chunk_change(base: np.ndarray, other: np.ndarray, perm: np.ndarray, n_joints: int) -> dict:
    """How far ``other`` lies from ``base`` (both (N, Tf, D) chunks), relative to the spread of
    ``base`` across samples (``base`` against ``base[perm]``): ``ratio`` over every output
    dimension in units of its standard deviation over the samples, and the same per output
    group (joints, wrist position, wrist angles), with the raw RMS change of each group
    (rad, mm, rad) and of the wrist position at the chunk's last frame (mm)."""
    scale = base.reshape(len(base), -1).std(axis=0)
    scale = np.where(scale > 1e-9, scale, 1.0)

    def flat(x: np.ndarray) -> np.ndarray:
        return x.reshape(len(x), -1) / scale

    spread = _rms(flat(base[perm]) - flat(base))
    out = {"ratio": _rms(flat(other) - flat(base)) / max(spread, 1e-12)}
    groups = {
        "joints": slice(0, n_joints),
        "wrist_pos": slice(n_joints, n_joints + 3),
        "wrist_rot": slice(n_joints + 3, n_joints + 6),
    }
    for name, sl in groups.items():
        d, s = other[..., sl] - base[..., sl], base[perm][..., sl] - base[..., sl]
        unit = 1000.0 if name == "wrist_pos" else 1.0
        out[f"{name}_ratio"] = _rms(d) / max(_rms(s), 1e-12)
        out[f"{name}_rms"] = unit * _rms(d) / np.sqrt(d.shape[1])  # per frame
    last = other[:, -1, n_joints : n_joints + 3] - base[:, -1, n_joints : n_joints + 3]
    out["end_wrist_mm"] = 1000.0 * float(np.mean(np.linalg.norm(last, axis=1)))
    return out


def perturbations(
    inputs: Mapping[str, np.ndarray],
    perm: np.ndarray,
    rng: np.random.Generator,
    mean_force: float,
    pose_noise: tuple[float, float],
    forecasts: Mapping[str, np.ndarray] | None = None,
) -> dict[str, dict[str, np.ndarray]]:
    """The changed inputs of every row of the sensitivity table (name -> inputs).

    ``forecasts`` (TaFo-Net variant -> desired forces (N, Tf, F)) adds a row per variant: its
    forecasts in place of the recorded ones; ``pose_noise`` = (position [m], yaw [rad]) std
    of the Gaussian noise on every frame of the object pose history."""
    base = dict(inputs)
    flags = inputs["contacts"][:, -1:, :]  # the heuristic rule: the last frame's contacts
    desired = inputs["desired_forces"]
    pose = inputs["object_pose"]
    noise = rng.normal(size=pose.shape) * np.array([pose_noise[0], pose_noise[0], pose_noise[1]])
    rows = {
        "desired forces zeroed": {"desired_forces": np.zeros_like(desired)},
        "desired forces of another sample": {"desired_forces": desired[perm]},
        "desired forces = heuristic rule": {
            "desired_forces": np.broadcast_to(mean_force * flags, desired.shape).copy()
        },
        **{
            f"desired forces of {name}": {"desired_forces": f.astype(np.float32)}
            for name, f in (forecasts or {}).items()
        },
        "measured forces zeroed": {"forces": np.zeros_like(inputs["forces"])},
        "contacts and forces zeroed": {
            "forces": np.zeros_like(inputs["forces"]),
            "contacts": np.zeros_like(inputs["contacts"]),
        },
        "object pose history perturbed": {"object_pose": (pose + noise).astype(np.float32)},
        "goal of another sample (control)": {"goal": inputs["goal"][perm]},
    }
    return {name: {**base, **change} for name, change in rows.items()}


def sensitivity(
    dexmove: Any,
    inputs: Mapping[str, np.ndarray],
    rows: Mapping[str, Mapping[str, np.ndarray]],
    perm: np.ndarray,
    temperature: float,
    seed: int,
    others: Mapping[str, Any] | None = None,
) -> dict[str, dict]:
    """:func:`chunk_change` of every changed input of ``rows`` against the recorded inputs,
    the same sampler noise; at ``temperature`` > 0 also another seed (the sampler's own
    spread); ``others`` (name -> another DexMove-Policy) each on the recorded inputs."""
    n_joints = dexmove.config.n_joints
    base = chunks(dexmove, inputs, temperature, seed)
    out = {
        name: chunk_change(base, chunks(dexmove, x, temperature, seed), perm, n_joints)
        for name, x in rows.items()
    }
    if temperature > 0:
        again = chunks(dexmove, inputs, temperature, seed + 1)
        out["another sampler seed (control)"] = chunk_change(base, again, perm, n_joints)
    for name, model in (others or {}).items():
        other = chunks(model, inputs, temperature, seed)
        out[f"model {name} (same inputs)"] = chunk_change(base, other, perm, n_joints)
    return out


def forecasts(tafonets: Mapping[str, Any], inputs: Mapping[str, np.ndarray]) -> dict:
    """Every TaFo-Net's desired forces on the recorded inputs (name -> (N, Tf, F))."""
    t = {k: torch.as_tensor(inputs[k]) for k in TAFO_KEYS}
    with torch.no_grad():
        return {
            n: m.predict(t["tactile"], t["tafo_pose"], t["tafo_goal"]).forces.numpy()
            for n, m in tafonets.items()
        }


def forecast_gaps(pred: Mapping[str, np.ndarray], forces: np.ndarray, perm: np.ndarray) -> dict:
    """Each TaFo-Net variant's desired forces against ``tafonet``'s on the same inputs: the RMS
    gap over the spread of ``tafonet``'s across samples, the RMS gap itself and the forecasts'
    RMS (the force unit of the data); and (for every variant) the R^2 of the persistence
    forecast, the last measured force ``forces[:, -1]`` held over the horizon; that forecast
    is a row too (how far the desired forces are from what the history already holds)."""
    full = pred["tafonet"]
    spread = _rms(full[perm] - full)
    held = np.broadcast_to(forces[:, -1:, :], full.shape)
    out = {}
    for name, f in {**pred, "last measured force, held": held}.items():
        var = float(np.sum((f - f.mean(axis=0)) ** 2))
        out[name] = {
            "gap_ratio": _rms(f - full) / max(spread, 1e-12),
            "gap_rms": _rms(f - full) / np.sqrt(f[0].size),
            "rms": _rms(f) / np.sqrt(f[0].size),
            "persistence_r2": 1.0 - float(np.sum((f - held) ** 2)) / max(var, 1e-12),
        }
    return out


def force_persistence(force: np.ndarray, lengths: Sequence[int], horizon: int) -> list[float]:
    """R^2 of the persistence forecast on episodes' force frames (flat, (T, F)): how much of
    the force k = 1..``horizon`` frames ahead (clamped to the episode's last frame, as the
    training windows are) the current force explains. DexMove-Policy's training desired
    forces are exactly these future forces."""
    starts = np.cumsum(lengths) - np.asarray(lengths)
    out = []
    for k in range(1, horizon + 1):
        now, ahead = [], []
        for s, n in zip(starts, lengths, strict=True):
            i = np.arange(int(n) - 1)  # positions with a real future frame
            now.append(force[s + i])
            ahead.append(force[s + np.minimum(i + k, n - 1)])
        a, b = np.concatenate(ahead), np.concatenate(now)
        out.append(
            1.0 - float(np.sum((a - b) ** 2)) / max(float(np.sum((a - a.mean(0)) ** 2)), 1e-30)
        )
    return out


def paired_outcomes(rows: Sequence[Mapping[str, Any]], reference: str) -> dict[str, dict]:
    """Each method's rollouts against ``reference``'s on the same tasks (rows of evaluate's
    ``rollouts.csv`` / ``conditions.csv``: a task is (object, friction, yaw bin, episode,
    mass scale, tactile noise)): successes, rollouts, the discordant pairs (only the
    reference succeeded / only the method) and the exact two-sided McNemar p-value."""
    from scipy.stats import binomtest

    def key(r: Mapping[str, Any]) -> tuple:  # the grid's rows have no condition columns
        task = tuple(str(r[k]) for k in ("object_id", "friction", "bin", "episode"))
        return (*task, float(r.get("mass_scale") or 1.0), float(r.get("tactile_noise") or 0.0))

    def won(r: Mapping[str, Any]) -> bool:
        return str(r["success"]) in ("True", "true", "1")

    by: dict[str, dict[tuple, bool]] = {}
    for r in rows:
        by.setdefault(str(r["method"]), {})[key(r)] = won(r)
    if reference not in by:
        raise KeyError(f"no rollouts of the reference {reference!r}; methods: {sorted(by)}")
    ref = by[reference]
    out = {}
    for method, got in by.items():
        tasks = sorted(set(got) & set(ref))
        only_ref = sum(ref[t] and not got[t] for t in tasks)
        only_m = sum(got[t] and not ref[t] for t in tasks)
        d = only_ref + only_m
        out[method] = {
            "successes": sum(got[t] for t in tasks),
            "rollouts": len(tasks),
            "only_reference": only_ref,
            "only_method": only_m,
            "mcnemar_p": float(binomtest(only_m, d, 0.5).pvalue) if d else 1.0,
        }
    return out
