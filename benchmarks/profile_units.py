"""The unit counts of :mod:`benchmarks.profile_cost`: how many units of each row (a contacts
sample per mode, a synthesize configuration, a training step per model, ...) a profile's params
ask for. The benchmark multiplies them by the CPU-s per unit it measures."""

from __future__ import annotations

from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
STAGES = (
    "decompose",
    "contacts",
    "synthesize",
    "held_states",
    "primitives",
    "held_policy",
    "release",
    "train",
    "evaluate",
)
MASKS = 32  # release: every finger mask
FRICTIONS = 2  # evaluate: friction A and B


def unit_counts(sections: dict, accept_push: float, ycb_objects: int) -> dict[str, float]:
    """How many units of each row the profile's params ask for."""
    from pipeline.runner import load_configs

    cfg = load_configs(sections, list(STAGES))
    dec = cfg["decompose"]
    if dec.objects:
        n_obj = len(dec.objects)
    elif dec.source == "procedural":
        import yaml

        n_obj = len(yaml.safe_load((REPO / "assets/objects/catalog.yaml").read_text())["objects"])
    else:
        n_obj = ycb_objects
    n_held = len(dec.split.held_out) if dec.source == "procedural" else 0
    n_obj += (n_obj - n_held) * len(dec.scales)  # copies of the training objects only
    con, syn, tr, ev = cfg["contacts"], cfg["synthesize"], cfg["train"], cfg["evaluate"]
    out = {"decompose": n_obj}
    for mode in con.modes:
        out[f"contacts:{mode}"] = n_obj * con.samples(mode)
    per_obj = con.samples("push") * accept_push if "push" in con.modes else 0.0
    if syn.configs_per_object:
        per_obj = min(per_obj, syn.configs_per_object)
    n_train = max(0, n_obj - n_held)  # synthesize and the demonstrations: training objects
    out["synthesize"] = n_train * per_obj
    out["held_states"] = len(cfg["held_states"].skills) * cfg["held_states"].max_attempts
    pr, hp = cfg["primitives"], cfg["held_policy"]
    out["primitives:demos"] = len(pr.skills) * (pr.demos + pr.eval_episodes)
    out["primitives:train"] = len(pr.skills) * pr.policy.steps
    out["primitives:eval"] = len(pr.skills) * pr.eval_episodes
    out["held_policy"] = len(hp.skills) * hp.attempts
    out["release"] = len(cfg["release"].skills) * MASKS * cfg["release"].trials_per_mask
    for m in tr.models:
        sec = tr.contact if m == "contact" else tr.dexmove if m == "dexmove" else tr.tafonet
        out[f"train:{m}"] = sec.steps
    out["train:demos"] = tr.dexmove.demos_per_object * n_train
    out["evaluate"] = len(ev.methods) * FRICTIONS * ev.n_bins * ev.episodes_per_cell
    return out
