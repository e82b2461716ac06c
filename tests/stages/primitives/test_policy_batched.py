"""The batched act of the frozen base policy: the single-env path's semantics per env."""

import numpy as np
import pytest

from stages.primitives.policy import (
    BatchedFlowPolicy,
    FlowSkillPolicy,
    SkillFlowConfig,
    SkillFlowNet,
)
from stages.primitives.skill import SkillError


def _policy(ensemble: bool, execute: int, temperature: float = 0.5) -> FlowSkillPolicy:
    cfg = SkillFlowConfig(
        obs_dim=5, action_dim=4, horizon=4, width=32, depth=2, temperature=temperature
    )
    net = SkillFlowNet(cfg)
    rng = np.random.default_rng(0)
    net.fit_normalization(
        {"obs": rng.normal(size=(64, 2, 5)), "actions": rng.normal(size=(64, 4, 4))}
    )
    return FlowSkillPolicy("T", net, 0, execute, ensemble, 0.3)


def _histories(t: int, n: int) -> np.ndarray:
    rng = np.random.default_rng(100 + t)
    return rng.normal(size=(n, 2, 5)).astype(np.float32)


@pytest.mark.parametrize("ensemble,execute", [(True, 2), (False, 3), (True, 1)])
def test_exact_mode_is_bit_identical_to_single_policies(ensemble, execute):
    base = _policy(ensemble, execute)
    n, seeds = 5, [3, 1, 4, 1, 5]
    batched = BatchedFlowPolicy(base, n, exact=True)
    singles = [_policy(ensemble, execute) for _ in range(n)]
    for i, s in enumerate(seeds):
        batched.reset(i, s)
        singles[i].seed = s
        singles[i].reset()
    for t in range(9):
        h = _histories(t, n)
        rows = [i for i in range(n) if (i + t) % 4 != 0]  # some environments sit a step out
        out = batched.act(h[rows], rows)
        for k, i in enumerate(rows):
            assert np.array_equal(out[k], singles[i].act(h[i]))


def test_block_mode_matches_closely_and_does_not_depend_on_batch_composition():
    base = _policy(True, 2)
    ref = _policy(True, 2)
    n = 20
    wide = BatchedFlowPolicy(base, n)
    alone = BatchedFlowPolicy(base, 1)
    wide_out, alone_out = [], []
    for i in range(n):
        wide.reset(i, 7 + i)
    alone.reset(0, 7 + 3)
    ref.seed = 10
    ref.reset()
    for t in range(6):
        h = _histories(t, n)
        wide_out.append(wide.act(h, list(range(n)))[3])
        alone_out.append(alone.act(h[3:4], [0])[0])
        assert np.allclose(wide_out[-1], ref.act(h[3]), atol=1e-5)
    # environment 3's actions are the same whether 19 others predict with it or none
    assert np.array_equal(np.array(wide_out), np.array(alone_out))


def test_bad_shapes_and_block_are_refused():
    with pytest.raises(SkillError, match="block 4 must be >= 8"):
        BatchedFlowPolicy(_policy(True, 2), 2, block=4)
    b = BatchedFlowPolicy(_policy(True, 2), 2)
    with pytest.raises(SkillError, match="histories shape"):
        b.act(np.zeros((2, 3, 5)), [0, 1])
