"""Tests of the generic flow-matching loss and ODE sampler."""

import math

import numpy as np
import pytest
import torch

from stages.policies import flow
from stages.policies.base import PolicyModel
from stages.policies.common import PolicyConfigError
from stages.policies.layers import TimeEmbedding, mlp
from stages.policies.training import TrainConfig, Trainer


def test_interpolate_endpoints_and_midpoint():
    x0, x1 = torch.zeros(3, 2), torch.ones(3, 2) * 4.0
    t = torch.tensor([0.0, 0.25, 1.0])
    xt = flow.interpolate(x0, x1, t)
    assert torch.equal(xt[:, 0], torch.tensor([0.0, 1.0, 4.0]))


def test_loss_is_zero_for_the_exact_velocity_of_a_point_mass():
    # For X_1 = c, the marginal velocity is (c - x) / (1 - t) = X_1 - X_0 exactly.
    c = torch.tensor([[0.5, -2.0]]).repeat(64, 1)
    gen = torch.Generator().manual_seed(0)
    exact = flow.flow_matching_loss(lambda x, t: (c - x) / (1.0 - t[:, None]), c, gen)
    wrong = flow.flow_matching_loss(lambda x, t: (x - c) / (1.0 - t[:, None]), c, gen)
    assert exact.item() < 1e-8
    assert wrong.item() > 0.1


@pytest.mark.parametrize("method", flow.SAMPLERS)
def test_sampler_integrates_a_constant_field_exactly(method):
    x0 = torch.randn(5, 3, generator=torch.Generator().manual_seed(1))
    a = torch.tensor([1.0, -2.0, 0.5])
    x1 = flow.sample_flow(lambda x, t: a.expand_as(x), x0, steps=3, method=method)
    torch.testing.assert_close(x1, x0 + a)


def test_heun_is_second_order_and_more_accurate_than_euler():
    x0 = torch.ones(1, 1)
    err = {}
    for method in flow.SAMPLERS:
        for k in (4, 8):
            x1 = flow.sample_flow(lambda x, t: x, x0, steps=k, method=method)
            err[method, k] = abs(x1.item() - math.e)
    assert err["heun", 4] < err["euler", 4] / 10
    assert err["euler", 4] / err["euler", 8] == pytest.approx(2.0, rel=0.15)
    assert err["heun", 4] / err["heun", 8] == pytest.approx(4.0, rel=0.2)


def test_sampler_rejects_bad_arguments():
    with pytest.raises(PolicyConfigError, match="steps"):
        flow.sample_flow(lambda x, t: x, torch.zeros(1, 1), steps=0)
    with pytest.raises(PolicyConfigError, match="euler"):
        flow.sample_flow(lambda x, t: x, torch.zeros(1, 1), steps=2, method="rk4")
    with pytest.raises(PolicyConfigError, match="uniform"):
        flow.sample_times(3, kind="beta")


def test_logit_normal_times_lie_in_the_unit_interval():
    t = flow.sample_times(1000, torch.Generator().manual_seed(0), "logit_normal")
    assert 0.0 < t.min() and t.max() < 1.0
    assert abs(t.mean().item() - 0.5) < 0.03


class ToyFlow(PolicyModel):
    """Flow over x in R^2 given a label c in {-1, +1}."""

    def __init__(self) -> None:
        super().__init__()
        torch.manual_seed(0)
        self.time = TimeEmbedding(64)
        self.net = mlp([2 + 1 + 64, 128, 128, 2])

    def batch_spec(self):
        return {"x": (2,), "c": (1,)}

    def velocity(self, x, t, c):
        return self.net(torch.cat([x, c, self.time(t)], dim=-1))

    def loss(self, batch, generator=None):
        return flow.flow_matching_loss(
            lambda x, t: self.velocity(x, t, batch["c"]), batch["x"], generator
        )


def toy_data(n: int, seed: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    c = rng.choice([-1.0, 1.0], size=(n, 1))
    mean = np.concatenate([1.5 * c, -0.5 * c], axis=1)
    std = np.where(c > 0, [0.3, 0.6], [0.6, 0.3])
    return {"x": mean + std * rng.normal(size=(n, 2)), "c": c}


@pytest.mark.slow
def test_sampler_reproduces_a_toy_conditional_distribution():
    model = ToyFlow()
    cfg = TrainConfig(steps=1200, batch_size=256, lr=2e-3, schedule="cosine", seed=0)
    result = Trainer(model, toy_data(4096, seed=0), cfg).run()
    assert np.mean(result.losses[-100:]) < 0.8 * np.mean(result.losses[:100])
    gen = torch.Generator().manual_seed(3)
    for c, mean, std in ((1.0, [1.5, -0.5], [0.3, 0.6]), (-1.0, [-1.5, 0.5], [0.6, 0.3])):
        cond = torch.full((4000, 1), c)
        x0 = torch.randn(4000, 2, generator=gen)
        field = lambda x, t, cond=cond: model.velocity(x, t, cond)  # noqa: E731
        x = flow.sample_flow(field, x0, 10, "heun").numpy()
        np.testing.assert_allclose(x.mean(0), mean, atol=0.08)
        np.testing.assert_allclose(x.std(0), std, atol=0.08)
