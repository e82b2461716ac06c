"""Named seed streams: every random draw of training and evaluation has its own stream.

A stream is a purpose name of :data:`STREAMS` (``demo.goal``, ``evaluate.goal``, ...) and
draw ``index`` of it comes from ``(seed, index)`` with the name's 32-bit key as NumPy's
``SeedSequence`` spawn key. Streams of different names never share a state, whatever their
seeds: evaluation goals (``evaluate.*``) are not the demonstrations', the DAgger round's or
the expert's for any pair of ``train.seed`` and ``evaluate.seed`` (the old scheme,
``item_rng(seed, k)`` everywhere, gave evaluation seed 0 the demonstrations' goals of training
seed 0). They are also disjoint from :func:`pipeline.registry.item_rng` (no spawn key), which
the data stages (contacts, synthesize) use. Results stay pure functions of (seed, index).
"""

from __future__ import annotations

import hashlib

import numpy as np

__all__ = ["STREAMS", "TRAINING_GOAL_STREAMS", "stream_key", "stream_rng", "stream_seed"]

STREAMS = (
    "demo.goal",  # scripted demonstrations: goal of rollout k of an object
    "demo.fit",  # ... and the random turn/shift of its refitted start placement
    "expert.goal",  # the contact-building policy's expert placements: goal k of an object
    "contact.cloud",  # ... the observed training cloud of its sample k (train.contact.cloud)
    "dagger.goal",  # DAgger round: goal of rollout k
    "dagger.place",  # ... its randomized pinch placement and takeover
    "dagger.sample",  # ... the policy's sampler noise
    "evaluate.goal",  # evaluation: the goal of task k (the same for every method)
    "evaluate.sample",  # ... the placement and planner sampling of task k
    "evaluate.cloud",  # ... the observed point cloud of task k (learned placement)
    "evaluate.tactile_noise",  # ... the tactile noise of task k's noisy rollouts
)
"""Every stream name (a new purpose gets a new name here, never a seed offset)."""

TRAINING_GOAL_STREAMS = ("demo.goal", "expert.goal", "dagger.goal")
"""The streams that draw goals a model is trained on."""


def stream_key(name: str) -> int:
    """The 32-bit key of stream ``name`` (the first 4 bytes of its SHA-256).

    Raises:
        ValueError: ``name`` is not one of :data:`STREAMS`.
    """
    if name not in STREAMS:
        raise ValueError(f"unknown seed stream {name!r}; valid: {list(STREAMS)}")
    return int.from_bytes(hashlib.sha256(name.encode()).digest()[:4], "little")


def _sequence(seed: int, name: str, index: int) -> np.random.SeedSequence:
    return np.random.SeedSequence(
        [int(seed) & 0xFFFFFFFF, int(index)], spawn_key=(stream_key(name),)
    )


def stream_rng(seed: int, name: str, index: int) -> np.random.Generator:
    """The generator of draw ``index`` of stream ``name`` under base ``seed`` (PCG64)."""
    return np.random.Generator(np.random.PCG64(_sequence(seed, name, index)))


def stream_seed(seed: int, name: str, index: int) -> int:
    """A 63-bit seed (e.g. for a torch generator) of draw ``index`` of stream ``name``."""
    state = _sequence(seed, name, index).generate_state(2)
    return int((int(state[0]) << 31) ^ int(state[1])) & ((1 << 63) - 1)
