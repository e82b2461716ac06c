"""Masked synthesis, the residual commands and the rows' switches."""

import numpy as np
import pytest

from stages.compose.synthesis import (
    METHODS,
    blend,
    get_method,
    residual_command,
    stabilizer_command,
    synthesize,
)
from stages.release.masks import all_masks, expand_mask
from stages.sim.hand_spec import load_hand_spec

HAND = load_hand_spec("dexforge_right")


def _actions(rng, n, poison: float | None = None):
    a = rng.normal(0.0, 2.0, (n, HAND.n_action))
    if poison is not None:
        a[:, ::3] = poison
    return a


@pytest.mark.parametrize("poison", [None, np.nan, np.inf, -1e300])
def test_no_side_writes_the_others_dimensions_for_any_of_the_32_masks(poison):
    rng = np.random.default_rng(0)
    masks = all_masks(len(HAND.fingers))
    assert len(masks) == 32
    for mask in masks:
        am = expand_mask(HAND, mask)
        assert not np.any(am.task_a[:6]) and np.all(am.task_b[:6])  # the wrist is Task B's
        a_a, a_b = _actions(rng, 16), _actions(rng, 16)
        # a side's values (even NaN/inf) on the other's dimensions must not reach the output
        bad_a, bad_b = a_a.copy(), a_b.copy()
        bad_a[:, am.task_b] = np.nan if poison is None else poison
        bad_b[:, am.task_a] = np.nan if poison is None else poison
        out = synthesize(bad_a, bad_b, am.task_a, am.task_b)
        assert np.array_equal(out[:, am.task_a], a_a[:, am.task_a])
        assert np.array_equal(out[:, am.task_b], a_b[:, am.task_b])
        # changing one side's own-but-not-owned dims changes nothing
        again = synthesize(a_a, a_b, am.task_a, am.task_b)
        assert np.array_equal(again, np.where(am.task_a, a_a, a_b))


def test_overlapping_or_incomplete_masks_are_refused():
    am = expand_mask(HAND, np.array([1, 0, 1, 0, 1], dtype=bool))
    a = np.zeros(HAND.n_action)
    with pytest.raises(ValueError, match="disjoint"):
        synthesize(a, a, am.task_a, am.task_a | am.task_b)
    with pytest.raises(ValueError, match="disjoint"):
        synthesize(a, a, am.task_a, np.zeros_like(am.task_b))


def test_stabilizer_command_stays_within_beta_for_any_input():
    rng = np.random.default_rng(1)
    p = 9
    lo, hi = -0.5 * np.ones(p), 1.6 * np.ones(p)
    for _ in range(200):
        q_hold = rng.uniform(lo, hi)
        beta = rng.uniform(0.0, 0.4, p)
        u = rng.normal(0.0, 100.0, (8, p))
        u[0] = np.nan
        u[1] = np.inf
        u[2] = -np.inf
        u[3, ::2] = 1e308
        q = stabilizer_command(q_hold, u, beta, lo, hi)
        assert np.all(np.isfinite(q))
        assert np.all(q <= q_hold + beta + 1e-12) and np.all(q >= q_hold - beta - 1e-12)
        assert np.all(q >= lo) and np.all(q <= hi)
        assert np.array_equal(q[0], q_hold)  # NaN counts as no correction
    # full-scale residual reaches the bound (inside the range)
    q_hold = np.zeros(p)
    assert np.allclose(stabilizer_command(q_hold, np.ones(p), np.full(p, 0.1), lo, hi), 0.1)


def test_residual_command_is_bounded_and_zero_beta_dims_untouched():
    a = np.arange(28.0)
    beta = np.zeros(28)
    beta[:6] = 0.02
    out = residual_command(a, np.full(28, 7.0), beta)
    assert np.allclose(out[:6], a[:6] + 0.02) and np.array_equal(out[6:], a[6:])


def test_blend_keeps_the_wrist_task_bs_and_halves_the_fingers():
    a_a, a_b = np.ones(28), 3 * np.ones(28)
    out = blend(a_a, a_b)
    assert np.array_equal(out[:6], a_b[:6]) and np.allclose(out[6:], 2.0)


def test_rows_as_switches():
    assert list(METHODS)[:5] == ["Frozen", "Decomp.", "FullRes.", "Ours-ZS", "Ours"]
    assert METHODS["Frozen"].masked == "none" and not METHODS["Frozen"].stabilizer
    assert METHODS["Ours-ZS"].stabilizer and not METHODS["Ours-ZS"].b_residual
    assert METHODS["-Finger"].finger_mask == "11111"
    assert not METHODS["-Trans."].transition and not METHODS["-Task-A"].stabilizer
    assert METHODS["FullRes."].b_residual == "full"
    with pytest.raises(ValueError, match="unknown composition method 'Best'; valid: Frozen"):
        get_method("Best")
