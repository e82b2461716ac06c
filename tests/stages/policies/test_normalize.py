"""Tests of the per-feature normalizer."""

import numpy as np
import pytest
import torch

from stages.policies import Normalizer, NormalizerNotFittedError, PolicyError


def data(seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    x = rng.normal([1.0, -2.0, 0.003, 0.0], [0.5, 3.0, 0.001, 1.0], size=(50, 7, 4))
    x[..., 3] = rng.integers(0, 2, size=(50, 7))  # a binary flag
    return x.astype(np.float32)


def test_fit_pools_leading_dims_and_round_trips():
    x = data()
    norm = Normalizer((4,), "t").fit(x, identity=[3])
    stats = norm.stats()
    flat = x.reshape(-1, 4).astype(np.float64)
    np.testing.assert_allclose(stats.mean[:3], flat.mean(0)[:3], rtol=1e-5)
    np.testing.assert_allclose(stats.std[:3], flat.std(0)[:3], rtol=1e-5)
    assert stats.mean[3] == 0.0 and stats.std[3] == 1.0
    t = torch.from_numpy(x)
    z = norm.normalize(t)
    zf = z.reshape(-1, 4)
    torch.testing.assert_close(zf[:, :3].mean(0), torch.zeros(3), atol=1e-4, rtol=0)
    torch.testing.assert_close(zf[:, :3].std(0, correction=0), torch.ones(3), atol=1e-4, rtol=0)
    assert torch.equal(z[..., 3], t[..., 3])
    torch.testing.assert_close(norm.denormalize(z), t, atol=1e-6, rtol=1e-5)


def test_constant_feature_keeps_unit_std():
    x = np.ones((10, 2), dtype=np.float32)
    x[:, 0] = np.arange(10)
    norm = Normalizer((2,), "c").fit(x)
    assert norm.stats().std[1] == 1.0
    assert torch.isfinite(norm.normalize(torch.from_numpy(x))).all()


def test_multidimensional_features_and_state_dict_round_trip():
    x = np.random.default_rng(1).normal(size=(20, 3, 5)).astype(np.float32)
    norm = Normalizer((3, 5), "offsets").fit(x)
    other = Normalizer((3, 5), "offsets")
    other.load_state_dict(norm.state_dict())
    assert bool(other.fitted)
    t = torch.from_numpy(x)
    assert torch.equal(other.normalize(t), norm.normalize(t))


def test_errors_are_clear():
    norm = Normalizer((4,), "tactile")
    with pytest.raises(NormalizerNotFittedError, match="tactile"):
        norm.normalize(torch.zeros(4))
    with pytest.raises(PolicyError, match=r"does not end in \(4,\)"):
        norm.fit(np.zeros((5, 3)))
    with pytest.raises(PolicyError, match="NaN"):
        norm.fit(np.full((5, 4), np.nan))
    with pytest.raises(PolicyError, match="out of range"):
        norm.fit(np.zeros((5, 4)), identity=[4])
    with pytest.raises(PolicyError, match="zero samples"):
        norm.fit(np.zeros((0, 4)))
