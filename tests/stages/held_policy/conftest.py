"""Fixtures: a real chain of tiny artifacts through the runner (decompose of the ball, contacts,
held_states from IK seeds, primitives with one small GraspBall policy trained to succeed,
held_policy from that policy's rollouts, release on the policy library)."""

from pathlib import Path

import pytest

import stages  # noqa: F401  (registers the stages)
from pipeline.runner import RunSpec, run_stage

REPO = Path(__file__).resolve().parents[3]

TINY = {
    "decompose": {"objects": ["ball"], "scales": []},
    "contacts": {"modes": ["push"], "push_samples": 2},
    "held_states": {
        "skills": ["GraspBall"],
        "grasp_source": "ik_seed",
        "max_attempts": 4,
        "mcap_samples": 0,
    },
    # the smallest training found to give a GraspBall policy that mostly succeeds (~30 CPU-s)
    "primitives": {
        "skills": ["GraspBall"],
        "num_shards": 1,
        "demos": 32,
        "eval_episodes": 1,
        "mcap_samples": 0,
        "policy": {"steps": 2000, "batch_size": 128},
    },
    "held_policy": {"skills": ["GraspBall"], "attempts": 4, "chunk_size": 2},
    "release": {
        "held_source": "policy",
        "skills": ["GraspBall"],
        "task_b": ["OpenDoor"],
        "trials_per_mask": 1,
        "mcap_samples": 0,
        "trial": {"horizon_seconds": 0.1, "settle_seconds": 0.05},
    },
}
CHAIN = ("decompose", "contacts", "held_states", "primitives", "held_policy", "release")


def run(name: str, root: Path, sections=TINY, executor=None, **kw):
    return run_stage(RunSpec(name, sections, root, REPO, **kw), executor)


@pytest.fixture(scope="session")
def chain(tmp_path_factory) -> Path:
    """The data root of the tiny chain (every stage of CHAIN run once, one worker)."""
    root = tmp_path_factory.mktemp("held_policy_chain") / "data"
    for name in CHAIN:
        run(name, root)
    return root
