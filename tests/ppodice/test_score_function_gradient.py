"""
MultiDiscrete / MultiBinary: the swap-baseline score-function gradient is unbiased, checked against exhaustive
enumeration of every joint action, including at large discriminator outputs where treating the
Donsker-Varadhan softmax weights as constants is far off.
"""

import itertools
import math

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.distributions import BernoulliDistribution, MultiCategoricalDistribution

from sb3_ppodice.ppodice.divergences import divergence_estimate, logsumexp_without_each, swap_coefficients
from sb3_ppodice.ppodice.regularizer import sample_representation, score_function_surrogate

GAMMA = 0.9
NVEC = [3, 2]  # MultiDiscrete: 6 joint actions per row
N0, N = 2, 3  # rows of the a0 block and of the a' block: 6^2 * 6^3 = 7776 joint draws


def _setting(scale: float, seed: int = 0):
    """Policy logits (the parameters), fixed discriminator tables g0[i, a], g_next[i, a] and the stored g."""
    gen = th.Generator().manual_seed(seed)
    logits = th.randn(N0 + N, sum(NVEC), generator=gen, dtype=th.float64)
    table = scale * th.randn(N0 + N, math.prod(NVEC), generator=gen, dtype=th.float64)
    g_stored = scale * th.randn(N, generator=gen, dtype=th.float64)
    return logits, table, g_stored


def _joint_index(rep: th.Tensor) -> th.Tensor:
    """One-hot blocks -> index of the joint action (row-major over NVEC)."""
    index, offset = th.zeros(rep.shape[0], dtype=th.long), 0
    for k in NVEC:
        index = index * k + rep[:, offset : offset + k].argmax(dim=1)
        offset += k
    return index


def _exact_gradient(kind: str, logits: th.Tensor, table: th.Tensor, g_stored: th.Tensor) -> th.Tensor:
    """grad of E_{a0, a'}[D_hat] by summing over every joint action of every row (autograd through the probs)."""
    logits = logits.detach().requires_grad_(True)
    log_p = []  # per row, log pi(joint action)
    for row in range(N0 + N):
        parts, offset = [], 0
        for k in NVEC:
            parts.append(th.log_softmax(logits[row, offset : offset + k], dim=0))
            offset += k
        log_p.append(th.stack([parts[0][i] + parts[1][j] for i in range(NVEC[0]) for j in range(NVEC[1])]))
    joint = range(math.prod(NVEC))
    expected = th.zeros((), dtype=th.float64)
    for combo in itertools.product(joint, repeat=N0 + N):
        weight = th.exp(sum(log_p[row][a] for row, a in enumerate(combo)))
        g0 = th.stack([table[row, combo[row]] for row in range(N0)])
        g_next = th.stack([table[N0 + i, combo[N0 + i]] for i in range(N)])
        expected = expected + weight * divergence_estimate(kind, g0, g_stored, g_next, GAMMA)
    (grad,) = th.autograd.grad(expected, logits)
    return grad


def _draws(kind: str, logits: th.Tensor, table: th.Tensor, g_stored: th.Tensor, n_draws: int, swap: bool) -> th.Tensor:
    """Per draw, the gradient of the surrogate with respect to the logits: shape (n_draws, *logits.shape)."""
    gen = th.Generator().manual_seed(123)
    grads = []
    for _ in range(n_draws):
        params = logits.detach().requires_grad_(True)
        dist = MultiCategoricalDistribution(NVEC).proba_distribution(params)
        sample = sample_representation(dist, gen)
        index = _joint_index(sample.rep)
        rows = th.arange(N0 + N)
        g = table[rows, index]
        g0, g_next = g[:N0], g[N0:]
        if swap:
            g_swap = table[rows, _joint_index(sample.redraw)]
            coefs = swap_coefficients(kind, g0, g_stored, g_next, g_swap[:N0], g_swap[N0:], GAMMA)
            coef = th.cat([coefs.coef0, coefs.coef_next])
        else:  # the former estimator: DV softmax weights as constants, leave-one-out baseline on g
            r = g_stored - GAMMA * g_next
            d_g_next = GAMMA * (th.softmax(r, 0) if kind == "kl" else (1 + 0.5 * r) / N)
            d_g0 = th.full((N0,), (1 - GAMMA) / N0, dtype=th.float64)
            loo = lambda x: (x.sum() - x) / (x.numel() - 1)  # noqa: E731
            coef = th.cat([d_g0 * (g0 - loo(g0)), d_g_next * (g_next - loo(g_next))])
        (grad,) = th.autograd.grad(score_function_surrogate(sample, coef), params)
        grads.append(grad)
    return th.stack(grads)


@pytest.mark.parametrize("kind", ["kl", "chi2"])
@pytest.mark.parametrize("scale", [1.0, 10.0, 30.0])
def test_swap_estimator_is_unbiased_against_enumeration(kind: str, scale: float) -> None:
    logits, table, g_stored = _setting(scale)
    exact = _exact_gradient(kind, logits, table, g_stored)
    draws = _draws(kind, logits, table, g_stored, n_draws=3000, swap=True)
    mean = draws.mean(dim=0)
    standard_error = draws.std(dim=0) / math.sqrt(draws.shape[0])
    z = ((mean - exact).abs() / (standard_error + 1e-12)).flatten()
    # 25 components; |z| < 4.5 for all of them has probability > 0.9998 under unbiasedness
    assert float(z.max()) < 4.5, (z.max(), mean, exact)
    cosine = float(th.nn.functional.cosine_similarity(mean.flatten(), exact.flatten(), dim=0))
    assert cosine > 0.98


def test_the_check_can_fail_the_former_estimator_is_biased_at_large_outputs() -> None:
    logits, table, g_stored = _setting(30.0)
    exact = _exact_gradient("kl", logits, table, g_stored)
    draws = _draws("kl", logits, table, g_stored, n_draws=3000, swap=False)
    mean = draws.mean(dim=0)
    standard_error = draws.std(dim=0) / math.sqrt(draws.shape[0])
    z = ((mean - exact).abs() / (standard_error + 1e-12)).flatten()
    assert float(z.max()) > 6.0
    assert float((mean - exact).norm() / exact.norm()) > 0.3


@pytest.mark.parametrize("kind", ["kl", "chi2"])
def test_swap_coefficients_by_hand(kind: str) -> None:
    """Each coefficient is the change of the whole estimate when that row alone is swapped."""
    gen = th.Generator().manual_seed(1)
    g0, g0_swap = th.randn(4, generator=gen, dtype=th.float64), th.randn(4, generator=gen, dtype=th.float64)
    g, g_next, g_next_swap = (20 * th.randn(5, generator=gen, dtype=th.float64) for _ in range(3))
    coefs = swap_coefficients(kind, g0, g, g_next, g0_swap, g_next_swap, GAMMA)
    full = divergence_estimate(kind, g0, g, g_next, GAMMA)
    for i in range(4):
        swapped = g0.clone()
        swapped[i] = g0_swap[i]
        assert float(coefs.coef0[i]) == pytest.approx(float(full - divergence_estimate(kind, swapped, g, g_next, GAMMA)))
    for i in range(5):
        swapped = g_next.clone()
        swapped[i] = g_next_swap[i]
        expected = float(full - divergence_estimate(kind, g0, g, swapped, GAMMA))
        assert float(coefs.coef_next[i]) == pytest.approx(expected, rel=1e-9, abs=1e-12)


def test_kl_coefficients_keep_precision_when_one_row_dominates() -> None:
    g = th.zeros(3, dtype=th.float32)
    g_next = th.tensor([-60.0, 0.0, 0.0], dtype=th.float32)  # gamma = 1: r = [60, 0, 0]
    swap = th.zeros(3, dtype=th.float32)
    coefs = swap_coefficients("kl", th.zeros(1), g, g_next, th.zeros(1), swap, 1.0)
    # the dominating row swapped to r = 0: log(3) - log(e^60 + 2); the others change nothing
    expected = math.log(3.0) - (60.0 + math.log1p(2 * math.exp(-60.0)))
    np.testing.assert_allclose(coefs.coef_next.numpy(), [expected, 0.0, 0.0], atol=1e-5)


def test_bernoulli_redraw_is_independent_and_from_the_same_distribution() -> None:
    probs_logits = th.tensor([[2.0, -1.0, 0.0]]).repeat(20000, 1)
    dist = BernoulliDistribution(3).proba_distribution(probs_logits)
    sample = sample_representation(dist, th.Generator().manual_seed(0))
    expected = th.sigmoid(probs_logits[0])
    th.testing.assert_close(sample.rep.mean(0), expected, atol=0.015, rtol=0)
    th.testing.assert_close(sample.redraw.mean(0), expected, atol=0.015, rtol=0)
    # independent draws: P(both 1) = p^2
    th.testing.assert_close((sample.rep * sample.redraw).mean(0), expected**2, atol=0.015, rtol=0)


def test_logsumexp_without_each() -> None:
    x = th.tensor([800.0, 0.0, -3.0, 1.5], dtype=th.float64)
    ours = logsumexp_without_each(x)
    assert float(ours[0]) == pytest.approx(math.log(math.exp(0.0) + math.exp(-3.0) + math.exp(1.5)), rel=1e-12)
    for i in (1, 2, 3):
        assert float(ours[i]) == pytest.approx(800.0, rel=1e-12)  # e^800 dominates what is left
    small = th.tensor([0.3, -1.0, 2.0], dtype=th.float64)
    for i in range(3):
        rest = [float(v) for j, v in enumerate(small) if j != i]
        assert float(logsumexp_without_each(small)[i]) == pytest.approx(math.log(sum(math.exp(v) for v in rest)), rel=1e-12)
    assert float(logsumexp_without_each(th.tensor([2.0], dtype=th.float64))[0]) == -math.inf
