"""Success over training seeds: the per-skill summary and its table."""

import pytest

from stages.primitives.seeds import seed_summary, seed_table


def _metrics(policy: dict[str, int], expert: int = 64, n: int = 64) -> dict:
    return {
        s: {
            "expert": {"episodes": n, "success_rate": expert / n},
            "policy": {"episodes": n, "success_rate": round(k / n, 4)},
        }
        for s, k in policy.items()
    }


def test_mean_spread_and_t_interval_over_seeds():
    runs = {
        0: _metrics({"A": 50, "B": 64}),
        1: _metrics({"A": 62, "B": 64}),
        2: _metrics({"A": 56, "B": 64}),
    }
    out = seed_summary(runs)
    a = out["A"]["policy"]
    assert [a["seeds"][s]["successes"] for s in (0, 1, 2)] == [
        50,
        62,
        56,
    ]  # back from 4-digit rates
    assert a["mean"] == pytest.approx(56 / 64, abs=1e-4)
    assert a["sd"] == pytest.approx(6 / 64, abs=1e-4)  # sample sd of 50, 56, 62
    # t(0.975, 2) = 4.303: the interval of the mean is +-4.303 sd / sqrt(3)
    half = 4.3027 * (6 / 64) / 3**0.5
    assert a["ci95_mean"] == pytest.approx([56 / 64 - half, 1.0], abs=2e-4)  # clipped at 1
    assert (a["min"], a["max"]) == (round(50 / 64, 4), round(62 / 64, 4))
    # every seed's own Wilson interval holds its rate
    lo, hi = a["seeds"][0]["ci95"]
    assert lo < 50 / 64 < hi
    # a skill at 100 % on every seed: no spread, the interval clipped at 1
    b = out["B"]["policy"]
    assert b["sd"] == 0.0 and b["ci95_mean"] == [1.0, 1.0]
    table = seed_table(out, ["B", "A"])
    rows = table.splitlines()
    assert rows[2].startswith("| B |") and rows[3].startswith("| A | 50/64 [")
    assert "87.5 %" in rows[3] and "100.0 % (100)" in rows[3]


def test_runs_must_hold_the_same_skills():
    with pytest.raises(ValueError, match="different skills"):
        seed_summary({0: _metrics({"A": 1}), 1: _metrics({"B": 1})})
    with pytest.raises(ValueError, match="at least one"):
        seed_summary({})


def test_the_t_quantile_is_scipy_stats():
    from scipy.special import stdtrit
    from scipy.stats import t

    for df in range(1, 60):
        assert stdtrit(df, 0.975) == t.ppf(0.975, df)
