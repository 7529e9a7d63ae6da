"""The divergence estimators and the adaptive lambda, as pure functions."""

import math

import numpy as np
import pytest
import torch as th

from sb3_ppodice.ppodice.divergences import (
    adaptive_lambda,
    chi2_estimate,
    divergence_estimate,
    divergence_with_grads,
    kl_dv_estimate,
    logmeanexp,
)


def test_logmeanexp_matches_numpy():
    x = th.tensor([0.1, -3.0, 5.0, 2.0], dtype=th.float64)
    assert float(logmeanexp(x)) == pytest.approx(math.log(np.mean(np.exp(x.numpy()))), rel=1e-12)
    big = th.tensor([1000.0, 1000.0], dtype=th.float64)
    assert float(logmeanexp(big)) == pytest.approx(1000.0)


def test_estimates_by_hand():
    g0 = th.tensor([1.0, 2.0], dtype=th.float64)
    g = th.tensor([0.5, -0.5, 1.5], dtype=th.float64)
    gn = th.tensor([1.0, 0.0, 2.0], dtype=th.float64)
    gamma = 0.9
    r = g.numpy() - gamma * gn.numpy()
    kl = (1 - gamma) * 1.5 - math.log(np.mean(np.exp(r)))
    chi2 = (1 - gamma) * 1.5 - np.mean(r + r**2 / 4)
    assert float(kl_dv_estimate(g0, g, gn, gamma)) == pytest.approx(kl, rel=1e-12)
    assert float(chi2_estimate(g0, g, gn, gamma)) == pytest.approx(chi2, rel=1e-12)
    with pytest.raises(ValueError, match="kl"):
        divergence_estimate("js", g0, g, gn, gamma)


@pytest.mark.parametrize("kind", ["kl", "chi2"])
def test_analytic_grads_match_autograd(kind):
    gen = th.Generator().manual_seed(0)
    g0 = th.randn(7, generator=gen, dtype=th.float64, requires_grad=True)
    g = th.randn(9, generator=gen, dtype=th.float64, requires_grad=True)
    gn = th.randn(9, generator=gen, dtype=th.float64, requires_grad=True)
    est = divergence_estimate(kind, g0, g, gn, 0.97)
    auto = th.autograd.grad(est, [g0, g, gn])
    ours = divergence_with_grads(kind, g0.detach(), g.detach(), gn.detach(), 0.97)
    assert float(ours.estimate) == pytest.approx(float(est), rel=1e-12)
    for a, b in zip(auto, ours[1:]):
        th.testing.assert_close(a, b, rtol=1e-10, atol=1e-12)


def test_adaptive_lambda_is_quantile_of_abs_advantages():
    adv = th.tensor([[-3.0], [1.0], [0.5], [-0.2], [2.0]])  # [n, 1] like SB3: the authors' sort bug shape
    expected = np.quantile(np.abs(adv.numpy().ravel()), 0.9)
    assert float(adaptive_lambda(adv, 0.9)) == pytest.approx(expected, rel=1e-6)
    assert float(adaptive_lambda(adv, 1.0)) == pytest.approx(3.0)
    assert not adaptive_lambda(adv.requires_grad_(), 0.5).requires_grad


@pytest.mark.parametrize("n", [1, 2, 7, 64, 257])
@pytest.mark.parametrize("q", [0.1, 0.5, 0.9, 1.0])
def test_adaptive_lambda_equals_torch_quantile(n, q):
    adv = th.randn(n, generator=th.Generator().manual_seed(n))
    assert float(adaptive_lambda(adv, q)) == pytest.approx(float(th.quantile(adv.abs(), q)), rel=1e-6, abs=1e-7)
