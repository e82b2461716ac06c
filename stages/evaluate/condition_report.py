"""The conditions' figures and tables: the per-object ablation table with the heavy variants,
the tactile-noise curve (:mod:`stages.evaluate.conditions` says what the conditions are).

Every function takes the grid's records, the conditions' records and the condition settings
(:func:`settings`, kept in the shard summary), so the stage's metrics come out the same from one
shard or many. Every cell is a success rate with its 95 % Wilson interval and rollout count.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from stages.evaluate.config import EvaluateConfig
from stages.evaluate.report import _grid, _rate_cell, _rate_text

__all__ = [
    "ablation_markdown",
    "condition_metrics",
    "heavy_label",
    "noise_markdown",
    "noise_plot_rows",
    "settings",
]


def settings(cfg: EvaluateConfig) -> dict[str, Any]:
    """The settings the conditions' figures need (plain values, for the shard summary)."""
    return {
        "methods": list(cfg.methods),
        "mass_scales": list(cfg.mass_scales),
        "heavy_methods": list(cfg.heavy_run),
        "heavy_episodes_per_cell": cfg.heavy_episodes_per_cell,
        "tactile_noise": list(cfg.tactile_noise),
        "noise_methods": list(cfg.noise_run),
        "noise_episodes_per_cell": cfg.noise_episodes_per_cell,
    }


def heavy_label(obj: str, scale: float) -> str:
    """The ablation table's column of ``obj`` at mass ``scale``: ``"bowl"``, ``"bowl x3"``."""
    return obj if scale == 1.0 else f"{obj} x{scale:g}"


def _scales(s: Mapping[str, Any]) -> list[float]:
    return [1.0] + [float(m) for m in s["mass_scales"] if m != 1.0]


def _heavy_rows(
    grid: Sequence[Mapping], cond: Sequence[Mapping], s: Mapping, method: str, scale: float
) -> list[Mapping]:
    if scale == 1.0:  # the grid's rollouts of the heavy rollouts' tasks
        k = s["heavy_episodes_per_cell"]
        return [r for r in grid if r["method"] == method and r["episode"] < k]
    if method not in s["heavy_methods"]:
        return []
    return [
        r
        for r in cond
        if r["method"] == method and r["mass_scale"] == scale and r["tactile_noise"] == 0.0
    ]


def _noise_rows(
    grid: Sequence[Mapping], cond: Sequence[Mapping], s: Mapping, method: str, sigma: float
) -> list[Mapping]:
    if method not in s["noise_methods"]:
        return []
    if sigma == 0.0:  # the grid's rollouts of the same tasks as the noisy ones
        k = s["noise_episodes_per_cell"]
        return [r for r in grid if r["method"] == method and r["episode"] < k]
    return [
        r
        for r in cond
        if r["method"] == method and r["tactile_noise"] == sigma and r["mass_scale"] == 1.0
    ]


def condition_metrics(
    grid: Sequence[Mapping[str, Any]], cond: Sequence[Mapping[str, Any]], s: Mapping[str, Any]
) -> dict[str, Any]:
    """The conditions' figures.

    Returns:
        ``heavy``: method -> column (:func:`heavy_label`) -> rate cell, plus ``"all x<s>"``
        columns pooled over the objects, every column on the same tasks, the grid's first
        ``heavy_episodes_per_cell`` of each cell (mass 1: the grid's rollouts of them; another
        scale: the heavy rollouts, heavy_methods only); ``tactile_noise``: method (of
        noise_methods) -> ``sigma`` -> ``"<sigma>"`` -> rate cell and ``objects`` -> object ->
        ``"<sigma>"`` -> rate cell (sigma 0: the grid's rollouts of the noisy rollouts' tasks);
        ``targets``: the issue's heavy-object check where both rows ran.
    """
    objects = list(dict.fromkeys(str(r["object_id"]) for r in grid))
    heavy: dict[str, Any] = {}
    for m in s["methods"]:
        rows = {scale: _heavy_rows(grid, cond, s, m, scale) for scale in _scales(s)}
        row: dict[str, Any] = {}
        for o in objects:  # each object next to its heavy variants
            for scale, rs in rows.items():
                row[heavy_label(o, scale)] = _rate_cell([r for r in rs if r["object_id"] == o])
        for scale, rs in rows.items():
            row[f"all x{scale:g}"] = _rate_cell(rs)
        heavy[m] = row
    noise: dict[str, Any] = {}
    for m in s["noise_methods"]:
        curve: dict[str, Any] = {"sigma": {}, "objects": {o: {} for o in objects}}
        for sigma in s["tactile_noise"]:
            rows = _noise_rows(grid, cond, s, m, float(sigma))
            curve["sigma"][f"{sigma:g}"] = _rate_cell(rows)
            for o in objects:
                cell = _rate_cell([r for r in rows if r["object_id"] == o])
                curve["objects"][o][f"{sigma:g}"] = cell
        noise[m] = curve
    return {"heavy": heavy, "tactile_noise": noise, "targets": _targets(heavy, s)}


def _targets(heavy: Mapping[str, Any], s: Mapping[str, Any]) -> dict[str, Any]:
    """``no_shear_below_closed_loop_heavy_x<s>``: the full model's 95 % interval on the heavy
    objects lies above no_shear's (the paper: shear matters on heavy objects)."""
    out: dict[str, Any] = {}
    if not {"closed_loop", "no_shear"} <= set(s["heavy_methods"]):
        return out
    for scale in _scales(s)[1:]:
        col = f"all x{scale:g}"
        full, ablated = heavy["closed_loop"][col], heavy["no_shear"][col]
        if full["success_ci95"] and ablated["success_ci95"]:
            key = f"no_shear_below_closed_loop_heavy_x{scale:g}"
            out[key] = full["success_ci95"][0] > ablated["success_ci95"][1]
    return out


def ablation_markdown(metrics: Mapping[str, Any], s: Mapping[str, Any]) -> str:
    """The paper's per-object ablation table: rows methods, columns every object and its heavy
    variants, each cell rate [95 % Wilson] n=rollouts."""
    heavy = metrics["heavy"]
    if not heavy:
        return ""
    cols = [c for c in next(iter(heavy.values())) if not c.startswith("all ")]
    rows = [[m, *[_rate_text(v[c]) for c in cols]] for m, v in heavy.items()]
    scales = ", ".join(f"x{x:g}" for x in _scales(s)[1:]) or "none"
    lines = ["", f"Success [%] per object and heavy variant ({scales}):", ""]
    lines += _grid(["Method", *cols], rows)
    lines += [
        "",
        "Each cell: rate [95 % Wilson interval] n=rollouts, every column on the same tasks: "
        f"the grid's first {s['heavy_episodes_per_cell']} of each (yaw bin, friction) cell "
        "(an object's column: the grid's rollouts of those tasks; the per-object table above "
        "has all of them). `<object> x<s>`: the object with mass and inertia scaled by s (same "
        "geometry, friction and rest pose), run for "
        f"{', '.join(s['heavy_methods']) or 'no method'} (n=0: not run).",
    ]
    return "\n".join(lines) + "\n"


def noise_markdown(metrics: Mapping[str, Any], s: Mapping[str, Any]) -> str:
    """The tactile-noise curve as a table: rows method (and method, object with several
    objects), columns sigma."""
    noise = metrics["tactile_noise"]
    if not noise:
        return ""
    sig = [f"{x:g}" for x in s["tactile_noise"]]
    rows = []
    for m, v in noise.items():
        rows.append([m, *[_rate_text(v["sigma"][x]) for x in sig]])
        if len(v["objects"]) > 1:
            rows += [
                [f"{m}, {o}", *[_rate_text(c[x]) for x in sig]] for o, c in v["objects"].items()
            ]
    lines = ["", "Success [%] under tactile noise (sigma):", ""]
    lines += _grid(["Method", *[f"sigma {x}" for x in sig]], rows)
    lines += [
        "",
        "Each cell: rate [95 % Wilson interval] n=rollouts. Noise: zero-mean Gaussian on the "
        "per-finger force proxies and the tactile field's depth and shear channels that the "
        "planner's history sees (contact flags and the recorded rollout unchanged), sigma in "
        "units of each reading's training standard deviation (TaFo-Net's fitted normalizers); "
        f"{s['noise_episodes_per_cell']} rollout(s) per (yaw bin, friction) cell and sigma, on "
        "the grid's first tasks of each cell (sigma 0: the grid's rollouts of those tasks).",
    ]
    return "\n".join(lines) + "\n"


def noise_plot_rows(metrics: Mapping[str, Any], s: Mapping[str, Any]) -> list[dict[str, Any]]:
    """Rows ``sigma, <method>...`` (success rate per noise method) for ``dvc plots``."""
    noise = metrics["tactile_noise"]
    out = []
    for x in s["tactile_noise"]:
        row: dict[str, Any] = {"sigma": float(x)}
        for m, v in noise.items():
            rate = v["sigma"][f"{x:g}"]["success_rate"]
            row[m] = 0.0 if rate is None else rate
        out.append(row)
    return out if noise else []
