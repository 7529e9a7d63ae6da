"""Oracle tests of the pure diagnostics maths: discretised entropy, exact KL, entropy."""

import math

import numpy as np
import pytest
import torch as th
from scipy import integrate, stats
from stable_baselines3.common.distributions import (
    CategoricalDistribution,
    DiagGaussianDistribution,
    SquashedDiagGaussianDistribution,
    StateDependentNoiseDistribution,
)

from sb3_ppodice.common.distributions import (
    BernoulliParams,
    CategoricalParams,
    GaussianParams,
    MultiCategoricalParams,
    bin_edges,
    categorical_entropy,
    categorical_kl,
    discretized_entropy_from_cdf,
    discretized_gaussian_entropy,
    entropy,
    gaussian_bin_probabilities,
    gaussian_entropy,
    gaussian_kl,
    kl_divergence,
    params_from_sb3_distribution,
    squashed_gaussian_entropy,
)

LOG_1000 = math.log(1000)
LOG_2 = math.log(2)


def _scalar(value: th.Tensor) -> float:
    return float(value.reshape(-1)[0])


# ------------------------------------------------------------------------------------------------
# Discretised entropy: hand-computed values
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("low, high", [(-1.0, 1.0), (-2.0, 3.0)])
def test_uniform_on_the_bounds_gives_log_n_bins(low: float, high: float) -> None:
    value = discretized_entropy_from_cdf(lambda edges: (edges - low) / (high - low), low, high, n_bins=1000)
    assert _scalar(value) == pytest.approx(LOG_1000, abs=1e-9)


def test_tanh_of_wide_enough_gaussian_is_close_to_uniform() -> None:
    # tanh(N(0, 0.9^2)) is nearly uniform on [-1, 1] (the study's appendix): entropy just under log(1000)
    value = _scalar(discretized_gaussian_entropy(th.zeros(1, 1), th.full((1, 1), 0.9), -1.0, 1.0, 1000, squashed=True))
    assert LOG_1000 - 0.02 < value < LOG_1000
    # ... and much closer to it than the unsquashed N(0, 0.9^2) clipped to the same bounds
    clipped = _scalar(discretized_gaussian_entropy(th.zeros(1, 1), th.full((1, 1), 0.9), -1.0, 1.0, 1000))
    assert clipped < value - 0.1


@pytest.mark.parametrize("std", [1e-6, 0.0])
def test_near_deterministic_policy_approaches_zero(std: float) -> None:
    centre_of_a_bin = th.tensor([[0.0005]])  # bins of width 0.002 on [-1, 1]: a bin centre, not an edge
    value = _scalar(discretized_gaussian_entropy(centre_of_a_bin, th.full((1, 1), std), -1.0, 1.0, 1000))
    assert value == pytest.approx(0.0, abs=1e-9)
    squashed = _scalar(discretized_gaussian_entropy(th.tensor([[0.0]]), th.full((1, 1), 1e-6), -1.0, 1.0, 999, squashed=True))
    assert squashed == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("squashed", [False, True])
def test_point_mass_on_a_bin_edge_is_one_bin(squashed: bool) -> None:
    # std == 0: the whole mass in the bin [a_i, a_{i+1}) holding the mean, also exactly on an interior edge
    # (a tiny positive std there is a genuine half-and-half split, log 2); outside the bounds: an end bin
    edges = bin_edges(-1.0, 1.0, 1000)[0]
    actions = th.tensor([0.0, float(edges[3]), float(edges[-1]), -1.0, 1.0, -3.0, 3.0, 0.0005], dtype=th.float64)
    expected_bins = [500, 4, 999, 0, 999, 0, 999, 500]
    mean = (th.atanh(actions.clamp(-1 + 1e-15, 1 - 1e-15)) if squashed else actions)[None, :]
    zero = th.zeros_like(mean)
    probs = gaussian_bin_probabilities(mean, zero, -1.0, 1.0, 1000, squashed=squashed)[0]
    assert probs.argmax(dim=-1).tolist() == expected_bins
    assert th.equal(probs.max(dim=-1).values, th.ones(len(actions), dtype=th.float64))
    assert th.equal(probs.sum(dim=-1), th.ones(len(actions), dtype=th.float64))
    value = discretized_gaussian_entropy(mean, zero, -1.0, 1.0, 1000, squashed=squashed)
    assert th.equal(value, th.zeros_like(value)) and not th.signbit(value).any()  # exactly 0 (not -0.0)
    # A mix of zero and positive std in one batch: only the zero ones are point masses
    on_edge = th.tensor([[0.0, 0.0]], dtype=th.float64)
    mixed = discretized_gaussian_entropy(on_edge, th.tensor([[0.0, 1e-9]], dtype=th.float64), -1.0, 1.0, 1000)
    assert float(mixed[0, 0]) == 0.0 and float(mixed[0, 1]) == pytest.approx(LOG_2, abs=1e-9)


@pytest.mark.parametrize("squashed, std, tol", [(False, 1e4, 2e-3), (False, 1e6, 2e-5), (True, 1e5, 1e-3), (True, 1e7, 1e-5)])
def test_very_wide_distribution_piles_on_the_end_bins(squashed: bool, std: float, tol: float) -> None:
    # Half the mass lands on each end bin (out-of-bounds mass assigned there): entropy -> log(2)
    value = _scalar(discretized_gaussian_entropy(th.zeros(1, 1), th.full((1, 1), std), -1.0, 1.0, 1000, squashed=squashed))
    assert value == pytest.approx(LOG_2, abs=tol)
    assert value > LOG_2  # approached from above: the interior bins still hold a little mass


def test_bin_probabilities_by_hand() -> None:
    # N(0, 1) clipped to [-1, 1], 10 bins of width 0.2: the first bin holds all the mass below -0.8
    probs = gaussian_bin_probabilities(th.zeros(1, 1), th.ones(1, 1), -1.0, 1.0, n_bins=10)[0, 0]
    assert probs.shape == (10,)
    assert float(probs.sum()) == pytest.approx(1.0, abs=1e-12)
    assert float(probs[0]) == pytest.approx(stats.norm.cdf(-0.8), abs=1e-12)
    assert float(probs[-1]) == pytest.approx(stats.norm.cdf(-0.8), abs=1e-12)
    assert float(probs[4]) == pytest.approx(stats.norm.cdf(0.0) - stats.norm.cdf(-0.2), abs=1e-12)
    np.testing.assert_allclose(bin_edges(-1.0, 1.0, 10)[0].numpy(), np.linspace(-1, 1, 11)[1:-1], atol=1e-12)


def test_fast_path_matches_scipy_reference_across_chunks() -> None:
    # 120 states x 3 dims x 1000 bins spans many chunks; per-dimension bounds differ
    gen = th.Generator().manual_seed(0)
    mean = th.randn(120, 3, generator=gen, dtype=th.float64) * 1.5
    std = th.rand(120, 3, generator=gen, dtype=th.float64) * 2 + 1e-3
    low, high = np.array([-1.0, -2.0, 0.0]), np.array([1.0, 3.0, 0.5])
    fast = discretized_gaussian_entropy(mean, std, low, high, 1000)

    def scipy_cdf(edges: th.Tensor) -> th.Tensor:
        values = stats.norm.cdf(edges.numpy()[None, :, :], loc=mean.numpy()[:, :, None], scale=std.numpy()[:, :, None])
        return th.as_tensor(values)

    reference = discretized_entropy_from_cdf(scipy_cdf, low, high, 1000)
    assert fast.shape == (120, 3)
    np.testing.assert_allclose(fast.numpy(), reference.numpy(), atol=1e-9)
    # scipy.stats.entropy of the bin masses: an independent route to the same number for one row
    probs = gaussian_bin_probabilities(mean[:1], std[:1], low, high, 1000)[0, 1].numpy()
    assert float(fast[0, 1]) == pytest.approx(stats.entropy(probs), abs=1e-9)


def test_squashed_fast_path_matches_reference() -> None:
    mean, std = th.tensor([[0.3, -2.0]], dtype=th.float64), th.tensor([[0.5, 1.5]], dtype=th.float64)

    def tanh_gaussian_cdf(edges: th.Tensor) -> th.Tensor:
        return th.as_tensor(
            stats.norm.cdf(np.arctanh(edges.numpy())[None], loc=mean.numpy()[..., None], scale=std.numpy()[..., None])
        )

    reference = discretized_entropy_from_cdf(tanh_gaussian_cdf, -1.0, 1.0, 500, n_dims=2)
    fast = discretized_gaussian_entropy(mean, std, -1.0, 1.0, 500, squashed=True)
    np.testing.assert_allclose(fast.numpy(), reference.numpy(), atol=1e-9)


@pytest.mark.parametrize(
    "kwargs",
    [dict(n_bins=1), dict(n_bins=0), dict(low=1.0, high=-1.0), dict(low=-math.inf), dict(low=-2.0, squashed=True)],
)
def test_bad_discretisation_arguments_raise(kwargs: dict) -> None:
    arguments = dict(low=-1.0, high=1.0, n_bins=10, squashed=False) | kwargs
    with pytest.raises(ValueError):
        discretized_gaussian_entropy(th.zeros(1, 1), th.ones(1, 1), **arguments)


# ------------------------------------------------------------------------------------------------
# Exact KL: closed forms by hand, against torch.distributions, 0 when nothing changed
# ------------------------------------------------------------------------------------------------
def test_gaussian_kl_by_hand() -> None:
    # KL(N(0, 1) || N(1, 2^2)) = log 2 + (1 + 1) / 8 - 1/2
    expected = math.log(2) + 2 / 8 - 0.5
    value = gaussian_kl(th.zeros(1, 1), th.ones(1, 1), th.ones(1, 1), th.full((1, 1), 2.0))
    assert float(value[0]) == pytest.approx(expected, abs=1e-6)
    # Summed over dimensions: a second, identical dimension doubles it
    two_dims = gaussian_kl(th.zeros(1, 2), th.ones(1, 2), th.ones(1, 2), th.full((1, 2), 2.0))
    assert float(two_dims[0]) == pytest.approx(2 * expected, abs=1e-6)


def test_categorical_kl_by_hand() -> None:
    # 0.5 log(0.5 / 0.9) + 0.5 log(0.5 / 0.1)
    expected = 0.5 * math.log(0.5 / 0.9) + 0.5 * math.log(0.5 / 0.1)
    p, q = th.log(th.tensor([[0.5, 0.5]])), th.log(th.tensor([[0.9, 0.1]]))
    assert float(categorical_kl(p, q)[0]) == pytest.approx(expected, abs=1e-6)
    # A zero-probability action of p contributes 0 (no NaN); logits need not be normalised
    p_zero = th.tensor([[0.0, -math.inf, 0.0]])
    q_any = th.tensor([[1.0, 2.0, 3.0]])
    expected_zero = 0.5 * (math.log(0.5) - float(th.log_softmax(q_any, -1)[0, 0])) + 0.5 * (
        math.log(0.5) - float(th.log_softmax(q_any, -1)[0, 2])
    )
    assert float(categorical_kl(p_zero, q_any)[0]) == pytest.approx(expected_zero, abs=1e-6)


def test_kl_matches_torch_on_random_distributions() -> None:
    gen = th.Generator().manual_seed(1)
    m1, m2 = th.randn(50, 4, generator=gen, dtype=th.float64), th.randn(50, 4, generator=gen, dtype=th.float64)
    s1, s2 = th.rand(50, 4, generator=gen, dtype=th.float64) + 0.1, th.rand(50, 4, generator=gen, dtype=th.float64) + 0.1
    torch_kl = th.distributions.kl_divergence(th.distributions.Normal(m1, s1), th.distributions.Normal(m2, s2)).sum(-1)
    np.testing.assert_allclose(
        kl_divergence(GaussianParams(m1, s1), GaussianParams(m2, s2)).numpy(), torch_kl.numpy(), atol=1e-12
    )
    # Squashing both by tanh leaves the KL unchanged
    np.testing.assert_allclose(
        kl_divergence(GaussianParams(m1, s1, True), GaussianParams(m2, s2, True)).numpy(), torch_kl.numpy(), atol=1e-12
    )

    l1, l2 = th.randn(50, 5, generator=gen, dtype=th.float64), th.randn(50, 5, generator=gen, dtype=th.float64)
    cat = th.distributions.kl_divergence(th.distributions.Categorical(logits=l1), th.distributions.Categorical(logits=l2))
    np.testing.assert_allclose(kl_divergence(CategoricalParams(l1), CategoricalParams(l2)).numpy(), cat.numpy(), atol=1e-12)
    ber = th.distributions.kl_divergence(th.distributions.Bernoulli(logits=l1), th.distributions.Bernoulli(logits=l2)).sum(-1)
    np.testing.assert_allclose(kl_divergence(BernoulliParams(l1), BernoulliParams(l2)).numpy(), ber.numpy(), atol=1e-10)
    multi = kl_divergence(MultiCategoricalParams((l1[:, :2], l1[:, 2:])), MultiCategoricalParams((l2[:, :2], l2[:, 2:])))
    split = categorical_kl(l1[:, :2], l2[:, :2]) + categorical_kl(l1[:, 2:], l2[:, 2:])
    np.testing.assert_allclose(multi.numpy(), split.numpy(), atol=1e-12)


def test_kl_is_zero_when_nothing_changed() -> None:
    gen = th.Generator().manual_seed(2)
    mean, std, logits = th.randn(20, 3, generator=gen), th.rand(20, 3, generator=gen) + 0.1, th.randn(20, 6, generator=gen)
    for params in (GaussianParams(mean, std), CategoricalParams(logits), BernoulliParams(logits)):
        assert th.equal(kl_divergence(params, params), th.zeros(20, dtype=kl_divergence(params, params).dtype))


def test_kl_between_families_is_refused() -> None:
    with pytest.raises(TypeError):
        kl_divergence(GaussianParams(th.zeros(1, 1), th.ones(1, 1)), CategoricalParams(th.zeros(1, 2)))
    with pytest.raises(ValueError):
        kl_divergence(GaussianParams(th.zeros(1, 1), th.ones(1, 1)), GaussianParams(th.zeros(1, 1), th.ones(1, 1), True))


# ------------------------------------------------------------------------------------------------
# Entropy
# ------------------------------------------------------------------------------------------------
def test_entropy_by_hand() -> None:
    # N(0, 1): 0.5 log(2 pi e); N(0, 2^2) adds log 2; summed over dimensions
    assert float(gaussian_entropy(th.ones(1, 1))[0]) == pytest.approx(0.5 * math.log(2 * math.pi * math.e), abs=1e-6)
    assert float(gaussian_entropy(th.tensor([[1.0, 2.0]]))[0]) == pytest.approx(
        math.log(2 * math.pi * math.e) + math.log(2), abs=1e-6
    )
    assert float(categorical_entropy(th.zeros(1, 7))[0]) == pytest.approx(math.log(7), abs=1e-6)
    assert float(entropy(BernoulliParams(th.zeros(1, 3)))[0]) == pytest.approx(3 * math.log(2), abs=1e-6)


def test_squashed_gaussian_entropy_matches_numerical_integration() -> None:
    mu, sigma = 0.5, 0.8
    # H(tanh u) = H(u) + E[log(1 - tanh(u)^2)], the expectation by quadrature
    expectation, _ = integrate.quad(lambda u: stats.norm.pdf(u, mu, sigma) * math.log1p(-math.tanh(u) ** 2), -12, 12)
    expected = 0.5 * math.log(2 * math.pi * math.e * sigma**2) + expectation
    gen = th.Generator().manual_seed(3)
    value = squashed_gaussian_entropy(
        th.tensor([[mu]], dtype=th.float64), th.tensor([[sigma]], dtype=th.float64), 200_000, gen
    )
    assert float(value[0]) == pytest.approx(expected, abs=0.01)


def test_squashed_entropy_draws_on_the_generator_device(monkeypatch: pytest.MonkeyPatch) -> None:
    # On CUDA, th.randn(..., generator=<CPU generator>, device="cuda") raises; emulate that check on CPU
    # with the "meta" device, which holds shapes but no data
    real_randn = th.randn

    def strict_randn(
        *args: object, generator: th.Generator | None = None, device: object = None, **kwargs: object
    ) -> th.Tensor:
        if generator is not None and th.device(device or "cpu").type != generator.device.type:
            raise RuntimeError(f"Expected a '{th.device(device).type}' device type for generator but found 'cpu'")
        return real_randn(*args, generator=generator, device=device, **kwargs)  # type: ignore[call-overload]

    monkeypatch.setattr(th, "randn", strict_randn)
    mean, std = th.zeros(4, 2, dtype=th.float64, device="meta"), th.ones(4, 2, dtype=th.float64, device="meta")
    value = squashed_gaussian_entropy(mean, std, 3, th.Generator().manual_seed(0))
    assert value.shape == (4,) and value.device.type == "meta"
    # The draws are the generator's, whatever the device: the CPU result is the formula with those draws
    mean, std = th.tensor([[0.3, -1.0]], dtype=th.float64), th.tensor([[0.5, 2.0]], dtype=th.float64)
    value = squashed_gaussian_entropy(mean, std, 5, th.Generator().manual_seed(7))
    u = mean + std * real_randn((5, 1, 2), generator=th.Generator().manual_seed(7), dtype=th.float64)
    expected = gaussian_entropy(std) + th.log1p(-th.tanh(u) ** 2).sum(-1).mean(0)
    assert float(value[0]) == pytest.approx(float(expected[0]), abs=1e-12)
    assert entropy(GaussianParams(mean.to("meta"), std.to("meta"), squashed=True), 2, th.Generator()).device.type == "meta"


# ------------------------------------------------------------------------------------------------
# Reading SB3 distributions
# ------------------------------------------------------------------------------------------------
def test_params_from_sb3_distributions() -> None:
    mean, log_std = th.tensor([[0.1, -0.2]]), th.tensor([-0.5, 0.3])
    gaussian = params_from_sb3_distribution(DiagGaussianDistribution(2).proba_distribution(mean, log_std))
    assert isinstance(gaussian, GaussianParams) and not gaussian.squashed
    assert th.allclose(gaussian.std, th.exp(log_std).expand(1, 2))
    squashed = params_from_sb3_distribution(SquashedDiagGaussianDistribution(2).proba_distribution(mean, log_std[None]))
    assert isinstance(squashed, GaussianParams) and squashed.squashed
    logits = th.tensor([[0.0, 1.0, 2.0]])
    categorical = params_from_sb3_distribution(CategoricalDistribution(3).proba_distribution(logits))
    assert isinstance(categorical, CategoricalParams)
    assert th.allclose(th.softmax(categorical.logits, -1), th.softmax(logits, -1))
    # gSDE: the per-state marginal std sqrt(latent^2 @ std^2), the distribution of the action taken
    sde = StateDependentNoiseDistribution(2)
    sde.proba_distribution_net(latent_dim=3)
    latent, sde_log_std = th.tensor([[1.0, 2.0, 0.5]]), th.zeros(3, 2)
    marginal = params_from_sb3_distribution(sde.proba_distribution(mean, sde_log_std, latent))
    assert isinstance(marginal, GaussianParams)
    assert th.allclose(marginal.std, th.sqrt((latent**2) @ th.ones(3, 2)), atol=1e-5)
