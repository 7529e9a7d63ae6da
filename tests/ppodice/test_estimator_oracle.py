"""
The estimator against analytic divergences, with gamma = 0: ``(s0, a0) ~ P`` and ``(s, a) ~ Q`` Gaussian, the
discriminator trained on fresh samples every step and evaluated on held-out samples.
"""

import math

import numpy as np
import pytest
import torch as th
from gymnasium import spaces

from sb3_ppodice.ppodice.disc_trainer import DiscriminatorTrainer
from sb3_ppodice.ppodice.discriminator import DiscBatch, Discriminator
from sb3_ppodice.ppodice.divergences import divergence_estimate

OBS = spaces.Box(-np.inf, np.inf, (1,), np.float32)
ACT = spaces.Box(-np.inf, np.inf, (1,), np.float32)
MU_P = th.tensor([0.6, -0.4])  # (s, a) mean under P; Q is the standard normal
SIGMA = 1.0


def _kl_true() -> float:
    return 0.5 * float((MU_P**2).sum()) / SIGMA**2


def _chi2_true() -> float:
    # Pearson chi-square between equal-variance Gaussians: exp(|dmu|^2 / sigma^2) - 1 (finite: 2 s_Q^2 > s_P^2)
    return math.exp(float((MU_P**2).sum()) / SIGMA**2) - 1.0


def _batch(gen: th.Generator, n: int) -> DiscBatch:
    p = MU_P + SIGMA * th.randn(n, 2, generator=gen)
    q = SIGMA * th.randn(n, 2, generator=gen)
    nxt = th.zeros(n, 2)  # gamma = 0: the next block carries no weight
    xs = th.cat([p, q, nxt])
    return DiscBatch(xs[:, :1], xs[:, 1:], n, n)


def _fit(divergence: str, seed: int, steps: int = 1500, n: int = 256) -> float:
    th.manual_seed(seed)
    disc = Discriminator(OBS, ACT, [64, 64])
    trainer = DiscriminatorTrainer(disc, 1e-3, divergence, gamma=0.0, ortho_coef=1e-4, max_grad_norm=10.0)
    gen = th.Generator().manual_seed(1000 + seed)
    for _ in range(steps):
        trainer.train_steps(_batch(gen, n), 1)
    held_out = _batch(th.Generator().manual_seed(99_999 + seed), 20_000)
    with th.no_grad():
        g = disc(held_out.obs, held_out.rep)
    return float(divergence_estimate(divergence, g[:20_000], g[20_000:40_000], g[40_000:], 0.0))


@pytest.mark.parametrize("divergence, truth", [("kl", _kl_true()), ("chi2", _chi2_true())])
def test_estimate_within_10_percent_of_analytic(divergence, truth):
    estimates = [_fit(divergence, seed) for seed in range(3)]
    assert np.mean(estimates) == pytest.approx(truth, rel=0.10), (estimates, truth)
