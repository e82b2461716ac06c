"""Benchmark: two hands through contacts, synthesize and held_states on the same objects and
settings, and the ratios of the second hand's figures to the first's (issue 26's targets:
contacts acceptance and hold rate each >= 0.8x dexforge's own hand; synthesize episodes with
pad contact and tactile signal like the own hand's).

Per hand, in its own data folder (the tests' fast settings over the sizes given here):
decompose the objects, contacts (push and grasp samples), synthesize (configurations per
object), held_states (``PickCan``'s IK seed grasps, or those of ``--skills``). Figures:

- contacts acceptance: accepted / samples;
- hold rate: held states stored / attempts (held_states' disturbance test included);
- synthesize acceptance: configurations with at least one accepted push / configurations, and
  accepted pushes / pushes;
- pad-contact fraction: per episode, the fraction of its frames in which a pad touches the
  object (``observation.contact``), averaged over the episodes;
- tactile magnitude: per episode, the mean over its frames of the L2 norm of the whole tactile
  field (``observation.tactile``, every pad, marker and channel), averaged over the episodes.

Run from the repository root (the Menagerie hand needs ``$DEXFORGE_SHARED`` or ../shared):
    python -m benchmarks.hands [--hands dexforge_right menagerie_shadow_right]
        [--objects can_small] [--samples 32] [--configs 12] [--attempts 16] [--data DIR]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import copy  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import pyarrow.parquet as pq  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

import stages.held_states.stage  # noqa: E402, F401  (registers the stages)
import stages.synthesize.stage  # noqa: E402, F401
from pipeline.artifacts import read_manifest  # noqa: E402
from pipeline.runner import RunSpec, run_stage  # noqa: E402
from tests.settings import fast  # noqa: E402

STAGES = ("decompose", "contacts", "synthesize", "held_states")
FIGURES = (
    ("contacts acceptance", "contacts"),
    ("hold rate", "hold"),
    ("synthesize configs accepted", "configs"),
    ("synthesize pushes accepted", "pushes"),
    ("pad-contact fraction / episode", "pad_contact"),
    ("tactile magnitude / episode", "tactile"),
)


def sections(hand: str, args) -> dict:
    """The stage settings of one hand's run (the same for every hand but ``contacts.hand``)."""
    return {
        "decompose": {"objects": list(args.objects), "scales": []},
        "contacts": {
            "hand": hand,
            "modes": ["push", "grasp"],
            "push_samples": args.samples,
            "grasp_samples": args.samples,
        },
        "synthesize": {
            "num_shards": 1,
            "configs_per_object": args.configs,
            "mcap_episodes": 0,
        },
        "held_states": {
            "skills": list(args.skills),
            "grasp_source": "ik_seed",
            "max_attempts": args.attempts,
            "mcap_samples": 0,
        },
    }


def _counts(data: Path, stage: str) -> dict:
    total: dict = {}
    for shard in sorted((data / stage).glob("shard-*")):
        for k, v in read_manifest(shard)["counts"].items():
            total[k] = total.get(k, 0) + v
    return total


def episode_figures(data: Path) -> tuple[float, float, int]:
    """(mean pad-contact fraction, mean tactile magnitude, episodes) of a synthesize
    artifact's episodes (NaN when it has none)."""
    contact_frac, tactile = [], []
    for path in sorted((data / "synthesize").glob("shard-*/data/chunk-*/file-*.parquet")):
        table = pq.read_table(
            path, columns=["episode_index", "observation.contact", "observation.tactile"]
        )
        if table.num_rows == 0:
            continue
        episode = table.column("episode_index").to_numpy()
        contact = np.asarray(table.column("observation.contact").to_pylist(), dtype=np.float64)
        field = np.asarray(table.column("observation.tactile").to_pylist(), dtype=np.float64)
        norm = np.linalg.norm(field.reshape(len(field), -1), axis=1)
        for e in np.unique(episode):
            rows = episode == e
            contact_frac.append(float(np.mean(contact[rows].any(axis=1))))
            tactile.append(float(np.mean(norm[rows])))
    if not contact_frac:
        return float("nan"), float("nan"), 0
    return float(np.mean(contact_frac)), float(np.mean(tactile)), len(contact_frac)


def run_hand(hand: str, args, root: Path) -> dict:
    """Run the stages for one hand; its figures and CPU seconds."""
    data = root / hand.replace("/", "_")
    settings = fast(copy.deepcopy(sections(hand, args)))
    t0 = time.process_time()
    for stage in STAGES:
        run_stage(RunSpec(stage, settings, data, REPO))
    cpu = time.process_time() - t0
    c, s, h = _counts(data, "contacts"), _counts(data, "synthesize"), _counts(data, "held_states")
    pad, tac, episodes = episode_figures(data)
    return {
        "contacts": (c["accepted"], c["samples"]),
        "hold": (h["states"], h["attempts"]),
        "configs": (s["accepted_configs"], s["configs"]),
        "pushes": (s["episodes"], s["pushes"]),
        "pad_contact": pad,
        "tactile": tac,
        "episodes": episodes,
        "cpu": cpu,
    }


def _value(v) -> float:
    return v[0] / max(1, v[1]) if isinstance(v, tuple) else float(v)


def _cell(v) -> str:
    if isinstance(v, tuple):
        return f"{v[0]}/{v[1]} ({_value(v):.2f})"
    return "n/a" if np.isnan(v) else f"{v:.4g}"


def table(hands: list[str], results: list[dict]) -> str:
    """A markdown table: one row per figure, one column per hand, ratios to the first hand."""
    head = ["figure", *hands, *(f"{h} / {hands[0]}" for h in hands[1:])]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for label, key in FIGURES:
        base = _value(results[0][key])
        cells = [_cell(r[key]) for r in results]
        ratios = []
        for r in results[1:]:
            v = _value(r[key])
            bad = not base or np.isnan(base) or np.isnan(v)
            ratios.append("n/a" if bad else f"{v / base:.2f}x")
        lines.append("| " + " | ".join([label, *cells, *ratios]) + " |")
    lines.append("| " + " | ".join(["episodes", *(str(r["episodes"]) for r in results)]) + " |")
    lines.append("| " + " | ".join(["CPU s", *(f"{r['cpu']:.0f}" for r in results)]) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--hands", nargs="+", default=["dexforge_right", "menagerie_shadow_right"])
    p.add_argument("--objects", nargs="+", default=["can_small"])
    p.add_argument("--skills", nargs="+", default=["PickCan"])
    p.add_argument("--samples", type=int, default=32, help="push and grasp samples per object")
    p.add_argument("--configs", type=int, default=12, help="synthesize configurations/object")
    p.add_argument("--attempts", type=int, default=16, help="held_states attempts per skill")
    p.add_argument("--data", type=Path, default=None, help="data folder (default: a temp dir)")
    args = p.parse_args(argv)
    if "DEXFORGE_SHARED" not in os.environ and (REPO.parent / "shared").is_dir():
        os.environ["DEXFORGE_SHARED"] = str(REPO.parent / "shared")
    with tempfile.TemporaryDirectory() as tmp:
        root = args.data or Path(tmp)
        results = [run_hand(h, args, root) for h in args.hands]
    print(
        f"objects {args.objects}, skills {args.skills}: {args.samples} push + {args.samples} "
        f"grasp samples, {args.configs} synthesize configurations, {args.attempts} "
        f"held_states attempts per object (the tests' fast settings otherwise)"
    )
    print(table(args.hands, results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
