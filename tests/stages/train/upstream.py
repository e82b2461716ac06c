"""Real tiny upstream artifacts (decompose, contacts, synthesize) and tiny train params.

Shared by the train and evaluate tests (not a test module).
"""

from pathlib import Path

import stages.evaluate.stage  # noqa: F401  (registers every stage it reads)
import stages.train.stage  # noqa: F401
from pipeline.runner import RunSpec, run_stage
from tests.settings import fast

REPO = Path(__file__).resolve().parents[3]
TINY_TRAIN = {
    "history": 2,
    "future": 2,
    "checkpoint_every": 2,
    "log_every": 2,
    "tafonet": {"d_model": 8, "n_heads": 2, "spatial_dim": 8, "steps": 4, "batch_size": 4},
    "dexmove": {
        "d_model": 8,
        "n_heads": 2,
        "encoder_layers": 1,
        "decoder_layers": 1,
        "sampler_steps": 2,
        "steps": 4,
        "batch_size": 4,
    },
    "contact": {
        "n_points": 16,
        "point_width": 8,
        "d_model": 8,
        "n_blocks": 1,
        "sampler_steps": 2,
        "steps": 4,
        "batch_size": 4,
    },
}
SECTIONS = fast(
    {
        "decompose": {
            "objects": ["can_small", "book", "box"],
            "split": {"validation": [], "test": ["box"]},
        },
        "contacts": {"push_samples": 32, "grasp_samples": 0, "modes": ["push"]},
        "synthesize": {
            "num_shards": 1,
            "configs_per_object": 8,
            "chunk_size": 2,
            "mcap_episodes": 0,
        },
        "train": TINY_TRAIN,
    }
)


def sections(**over):
    """SECTIONS with section-level overrides, e.g. ``train={...}``."""
    out = {k: dict(v) for k, v in SECTIONS.items()}
    for name, values in over.items():
        out.setdefault(name, {}).update(values)
    return out


def run(stage, data, secs, **kw):
    return run_stage(
        RunSpec(stage=stage, sections=fast(secs), data_root=data, repo_root=REPO, **kw)
    )


def build_upstream(data: Path) -> Path:
    for stage in ("decompose", "contacts", "synthesize"):
        run(stage, data, SECTIONS)
    return data


def evaluate_sections(**over):
    """:func:`sections` of the evaluate tests: their train artifact holds every model (the
    DexMove ablations too), so the evaluate runs name the same train params."""
    from stages.train.config import MODELS

    train = {"models": list(MODELS), **over.pop("train", {})}
    return sections(train=train, **over)
