"""
Pure, vectorised functions on action distributions: exact KL, entropy and discretised entropy.

The functions take plain tensors (one row per state) and know nothing about SB3 models; the small
``*Params`` records and :func:`params_from_sb3_distribution` connect them to SB3's
:class:`~stable_baselines3.common.distributions.Distribution` objects.

Discretised entropy (the measure of spread used in the step-size study): split ``[low, high]`` of
each action dimension into ``n_bins`` equal bins, take the bin probabilities from the CDF,
``p_i = F(a_{i+1}) - F(a_i)``, with the outer edges at ``-inf`` and ``+inf``. The mass outside the
bounds therefore lands in the two end bins, which is what clipping (or the env's own bounds) does
to a sampled action. A uniform distribution on the bounds gives ``log(n_bins)``; a deterministic
policy gives 0; a very wide clipped or squashed Gaussian puts half its mass on each end bin and
gives ``log(2)``, although its differential entropy grows without bound.
"""

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import torch as th
from stable_baselines3.common.distributions import (
    BernoulliDistribution,
    CategoricalDistribution,
    DiagGaussianDistribution,
    Distribution,
    MultiCategoricalDistribution,
    SquashedDiagGaussianDistribution,
    StateDependentNoiseDistribution,
)

__all__ = [
    "BernoulliParams",
    "CategoricalParams",
    "DistributionParams",
    "GaussianParams",
    "MultiCategoricalParams",
    "bernoulli_entropy",
    "bernoulli_kl",
    "bin_edges",
    "categorical_entropy",
    "categorical_kl",
    "discretized_entropy_from_cdf",
    "discretized_gaussian_entropy",
    "entropy",
    "gaussian_bin_probabilities",
    "gaussian_entropy",
    "gaussian_kl",
    "kl_divergence",
    "multi_categorical_kl",
    "params_from_sb3_distribution",
    "squashed_gaussian_entropy",
]

_SQRT_HALF = math.sqrt(0.5)
# Largest number of (state, dim, edge) values evaluated at once: keeps the working set in cache
# (256 KiB of float64), which is several times faster than one big tensor.
_CHUNK_ELEMENTS = 2**15

Bounds = float | Sequence[float] | np.ndarray | th.Tensor


@dataclass(frozen=True)
class GaussianParams:
    """
    Diagonal Gaussian over ``d`` action dimensions, one row per state.

    :param mean: Means, shape ``(n, d)``
    :param std: Standard deviations, shape ``(n, d)``
    :param squashed: Whether the action is ``tanh`` of the Gaussian variable (SAC, PPO with gSDE and
        ``squash_output``); the action then lives in ``[-1, 1]``.
    """

    mean: th.Tensor
    std: th.Tensor
    squashed: bool = False


@dataclass(frozen=True)
class CategoricalParams:
    """
    :param logits: Unnormalised log-probabilities, shape ``(n, k)``
    """

    logits: th.Tensor


@dataclass(frozen=True)
class MultiCategoricalParams:
    """
    Independent categoricals (``MultiDiscrete``).

    :param logits: One ``(n, k_j)`` tensor per action dimension
    """

    logits: tuple[th.Tensor, ...]


@dataclass(frozen=True)
class BernoulliParams:
    """
    Independent Bernoullis (``MultiBinary``).

    :param logits: Log-odds, shape ``(n, d)``
    """

    logits: th.Tensor


DistributionParams = GaussianParams | CategoricalParams | MultiCategoricalParams | BernoulliParams


def params_from_sb3_distribution(distribution: Distribution) -> DistributionParams:
    """
    Read the parameters of an SB3 action distribution (after ``proba_distribution``).

    gSDE gives the per-state marginal Gaussian (``distribution.distribution``), which is the
    distribution of the action actually taken in that state.

    :param distribution: An SB3 distribution holding parameters
    :return: The matching ``*Params`` record
    """
    if isinstance(distribution, (DiagGaussianDistribution, StateDependentNoiseDistribution)):
        normal = distribution.distribution
        if isinstance(distribution, SquashedDiagGaussianDistribution):
            squashed = True
        elif isinstance(distribution, StateDependentNoiseDistribution):
            squashed = distribution.bijector is not None
        else:
            squashed = False
        return GaussianParams(mean=normal.mean, std=normal.stddev, squashed=squashed)
    if isinstance(distribution, CategoricalDistribution):
        return CategoricalParams(logits=distribution.distribution.logits)
    if isinstance(distribution, MultiCategoricalDistribution):
        return MultiCategoricalParams(logits=tuple(d.logits for d in distribution.distribution))
    if isinstance(distribution, BernoulliDistribution):
        return BernoulliParams(logits=distribution.distribution.logits)
    raise TypeError(f"Unsupported distribution {type(distribution).__name__}")


# ------------------------------------------------------------------------------------------------
# KL divergence, closed forms. Each returns one value per state, shape (n,), summed over dimensions.
# ------------------------------------------------------------------------------------------------
def gaussian_kl(mean_p: th.Tensor, std_p: th.Tensor, mean_q: th.Tensor, std_q: th.Tensor) -> th.Tensor:
    """
    KL(p || q) between diagonal Gaussians, summed over the last dimension.

    ``sum_d log(s_q / s_p) + (s_p^2 + (m_p - m_q)^2) / (2 s_q^2) - 1/2``. It is invariant under an
    invertible map applied to both, so it is also the exact KL between two tanh-squashed Gaussians.

    :param mean_p: Means of p, shape ``(n, d)``
    :param std_p: Standard deviations of p, shape ``(n, d)``
    :param mean_q: Means of q, shape ``(n, d)``
    :param std_q: Standard deviations of q, shape ``(n, d)``
    :return: Shape ``(n,)``
    """
    var_ratio = (std_p / std_q) ** 2
    mean_term = ((mean_p - mean_q) / std_q) ** 2
    return 0.5 * (var_ratio + mean_term - 1.0 - th.log(var_ratio)).sum(dim=-1)


def categorical_kl(logits_p: th.Tensor, logits_q: th.Tensor) -> th.Tensor:
    """
    KL(p || q) between categoricals given by logits, ``sum_k p_k (log p_k - log q_k)``.

    :param logits_p: Shape ``(n, k)``
    :param logits_q: Shape ``(n, k)``
    :return: Shape ``(n,)``
    """
    log_p = th.log_softmax(logits_p, dim=-1)
    log_q = th.log_softmax(logits_q, dim=-1)
    p = log_p.exp()
    # 0 * log(0 / q) = 0, also where log_p = -inf
    return th.where(p > 0, p * (log_p - log_q), th.zeros_like(p)).sum(dim=-1)


def multi_categorical_kl(logits_p: Sequence[th.Tensor], logits_q: Sequence[th.Tensor]) -> th.Tensor:
    """
    KL between products of independent categoricals: the sum of the per-dimension KLs.

    :param logits_p: One ``(n, k_j)`` tensor per dimension
    :param logits_q: One ``(n, k_j)`` tensor per dimension
    :return: Shape ``(n,)``
    """
    if len(logits_p) != len(logits_q):
        raise ValueError(f"logits_p has {len(logits_p)} dimensions, logits_q {len(logits_q)}")
    return th.stack([categorical_kl(lp, lq) for lp, lq in zip(logits_p, logits_q, strict=True)], dim=0).sum(dim=0)


def bernoulli_kl(logits_p: th.Tensor, logits_q: th.Tensor) -> th.Tensor:
    """
    KL(p || q) between independent Bernoullis given by log-odds, summed over the last dimension.

    :param logits_p: Shape ``(n, d)``
    :param logits_q: Shape ``(n, d)``
    :return: Shape ``(n,)``
    """
    p = th.sigmoid(logits_p)
    log_p, log_1mp = th.nn.functional.logsigmoid(logits_p), th.nn.functional.logsigmoid(-logits_p)
    log_q, log_1mq = th.nn.functional.logsigmoid(logits_q), th.nn.functional.logsigmoid(-logits_q)
    return (p * (log_p - log_q) + (1.0 - p) * (log_1mp - log_1mq)).sum(dim=-1)


def kl_divergence(p: DistributionParams, q: DistributionParams) -> th.Tensor:
    """
    Exact KL(p || q) per state, for two distributions of the same family.

    :param p: First distribution (e.g. the policy before the update)
    :param q: Second distribution (e.g. the policy after the update)
    :return: Shape ``(n,)``
    """
    if isinstance(p, GaussianParams) and isinstance(q, GaussianParams):
        if p.squashed != q.squashed:
            raise ValueError("KL between a squashed and an unsquashed Gaussian is not defined here")
        return gaussian_kl(p.mean, p.std, q.mean, q.std)
    if isinstance(p, CategoricalParams) and isinstance(q, CategoricalParams):
        return categorical_kl(p.logits, q.logits)
    if isinstance(p, MultiCategoricalParams) and isinstance(q, MultiCategoricalParams):
        return multi_categorical_kl(p.logits, q.logits)
    if isinstance(p, BernoulliParams) and isinstance(q, BernoulliParams):
        return bernoulli_kl(p.logits, q.logits)
    raise TypeError(f"KL between {type(p).__name__} and {type(q).__name__} is not supported")


# ------------------------------------------------------------------------------------------------
# Entropy (exact, or differential for Gaussians), one value per state, summed over dimensions
# ------------------------------------------------------------------------------------------------
def gaussian_entropy(std: th.Tensor) -> th.Tensor:
    """
    Differential entropy of a diagonal Gaussian, ``sum_d log(s_d) + 0.5 * log(2 pi e)``.

    :param std: Shape ``(n, d)``
    :return: Shape ``(n,)``
    """
    return (th.log(std) + 0.5 * (1.0 + math.log(2.0 * math.pi))).sum(dim=-1)


def squashed_gaussian_entropy(
    mean: th.Tensor, std: th.Tensor, n_samples: int = 1, generator: th.Generator | None = None
) -> th.Tensor:
    """
    Differential entropy of ``tanh(u)``, ``u ~ N(mean, std^2)``, in the squashed space ``[-1, 1]``.

    Change of variables: ``H(tanh u) = H(u) + E[sum_d log(1 - tanh(u_d)^2)]``; the expectation has no
    closed form and is estimated with ``n_samples`` draws per state from ``generator`` (so that the
    global torch random stream, which drives training, is left alone).

    :param mean: Shape ``(n, d)``
    :param std: Shape ``(n, d)``
    :param n_samples: Monte Carlo draws per state
    :param generator: Random generator for the draws. The draws are made on the generator's device (a
        plain ``th.Generator()`` is a CPU one) and then moved to ``mean``'s device, so a CPU generator
        works with CUDA tensors and gives the same draws whatever the device of ``mean``.
    :return: Shape ``(n,)``, on ``mean``'s device
    """
    if n_samples < 1:
        raise ValueError(f"n_samples must be >= 1, got {n_samples}")
    draw_device = generator.device if generator is not None else mean.device
    eps = th.randn((n_samples, *mean.shape), generator=generator, dtype=mean.dtype, device=draw_device).to(mean.device)
    u = mean + std * eps
    # log(1 - tanh(u)^2) = 2 * (log 2 - u - softplus(-2u)), stable for large |u|
    log_det = 2.0 * (math.log(2.0) - u - th.nn.functional.softplus(-2.0 * u))
    return gaussian_entropy(std) + log_det.sum(dim=-1).mean(dim=0)


def categorical_entropy(logits: th.Tensor) -> th.Tensor:
    """
    :param logits: Shape ``(n, k)``
    :return: ``-sum_k p_k log p_k``, shape ``(n,)``
    """
    log_p = th.log_softmax(logits, dim=-1)
    return th.special.entr(log_p.exp()).sum(dim=-1)


def bernoulli_entropy(logits: th.Tensor) -> th.Tensor:
    """
    :param logits: Log-odds, shape ``(n, d)``
    :return: Binary entropies per dimension, shape ``(n, d)`` (not summed)
    """
    p = th.sigmoid(logits)
    return -(p * th.nn.functional.logsigmoid(logits) + (1.0 - p) * th.nn.functional.logsigmoid(-logits))


def entropy(params: DistributionParams, n_samples: int = 1, generator: th.Generator | None = None) -> th.Tensor:
    """
    Entropy of the joint action distribution per state (summed over dimensions, SB3's convention):
    exact for categorical and Bernoulli, differential for Gaussians (Monte Carlo for squashed ones,
    see :func:`squashed_gaussian_entropy`).

    :param params: The distribution
    :param n_samples: Monte Carlo draws per state (squashed Gaussian only)
    :param generator: Random generator for those draws
    :return: Shape ``(n,)``
    """
    if isinstance(params, GaussianParams):
        if params.squashed:
            return squashed_gaussian_entropy(params.mean, params.std, n_samples=n_samples, generator=generator)
        return gaussian_entropy(params.std)
    if isinstance(params, CategoricalParams):
        return categorical_entropy(params.logits)
    if isinstance(params, MultiCategoricalParams):
        return th.stack([categorical_entropy(lg) for lg in params.logits], dim=0).sum(dim=0)
    if isinstance(params, BernoulliParams):
        return bernoulli_entropy(params.logits).sum(dim=-1)
    raise TypeError(f"Unsupported distribution parameters {type(params).__name__}")


# ------------------------------------------------------------------------------------------------
# Discretised entropy
# ------------------------------------------------------------------------------------------------
def _as_bounds(value: Bounds, n_dims: int) -> th.Tensor:
    bounds = th.as_tensor(np.asarray(value, dtype=np.float64), dtype=th.float64).reshape(-1)
    if bounds.numel() == 1:
        bounds = bounds.expand(n_dims)
    if bounds.numel() != n_dims:
        raise ValueError(f"Expected {n_dims} bounds, got {bounds.numel()}")
    return bounds


def bin_edges(low: Bounds, high: Bounds, n_bins: int, n_dims: int = 1) -> th.Tensor:
    """
    Interior edges of ``n_bins`` equal bins on ``[low, high]`` per dimension (the outer edges are
    ``-inf`` and ``+inf``, so the end bins also hold the mass outside the bounds).

    :param low: Lower bounds (scalar or one per dimension)
    :param high: Upper bounds (scalar or one per dimension)
    :param n_bins: Number of bins, >= 2
    :param n_dims: Number of dimensions when both bounds are scalars
    :return: Shape ``(d, n_bins - 1)``, float64
    """
    if n_bins < 2:
        raise ValueError(f"n_bins must be >= 2, got {n_bins}")
    n_dims = max(n_dims, int(np.asarray(low).size), int(np.asarray(high).size))
    lo, hi = _as_bounds(low, n_dims), _as_bounds(high, n_dims)
    if not (th.isfinite(lo).all() and th.isfinite(hi).all() and (hi > lo).all()):
        raise ValueError(f"Bounds must be finite with high > low, got low={lo.tolist()}, high={hi.tolist()}")
    fractions = th.arange(1, n_bins, dtype=th.float64) / n_bins
    return lo[:, None] + (hi - lo)[:, None] * fractions[None, :]


def _entropy_of_cdf(cdf: th.Tensor) -> th.Tensor:
    """Entropy of the bins whose interior edges have CDF values ``cdf`` (last axis), outer edges 0 and 1."""
    zeros = th.zeros((*cdf.shape[:-1], 1), dtype=cdf.dtype, device=cdf.device)
    probs = th.diff(th.cat([zeros, cdf, zeros + 1.0], dim=-1), dim=-1).clamp_min(0.0)
    return th.special.entr(probs).sum(dim=-1)


def discretized_entropy_from_cdf(
    cdf: Callable[[th.Tensor], th.Tensor], low: Bounds, high: Bounds, n_bins: int = 1000, n_dims: int = 1
) -> th.Tensor:
    """
    Discretised entropy of any distribution given its CDF (a reference implementation for tests and
    for distributions without a fast path).

    :param cdf: Maps interior edges of shape ``(d, n_bins - 1)`` to CDF values of shape
        ``(..., d, n_bins - 1)`` (leading axes, e.g. states, are kept)
    :param low: Lower bounds
    :param high: Upper bounds
    :param n_bins: Number of bins, >= 2
    :param n_dims: Number of dimensions when both bounds are scalars
    :return: Entropy in nats per dimension, shape ``(..., d)``
    """
    return _entropy_of_cdf(cdf(bin_edges(low, high, n_bins, n_dims)).to(th.float64))


def _padded_standard_edges(low: Bounds, high: Bounds, n_bins: int, n_dims: int, squashed: bool) -> th.Tensor:
    """Edges ``[-inf, interior..., +inf]`` in the Gaussian variable's space, shape ``(d, n_bins + 1)``."""
    edges = bin_edges(low, high, n_bins, n_dims)
    if squashed:
        if (edges.abs() >= 1.0).any():
            raise ValueError("A squashed Gaussian lives in [-1, 1]: pass low >= -1 and high <= 1")
        edges = th.atanh(edges)
    inf = th.full((edges.shape[0], 1), math.inf, dtype=th.float64)
    return th.cat([-inf, edges, inf], dim=1)


def _gaussian_bin_probs_chunk(mean: th.Tensor, std: th.Tensor, edges: th.Tensor) -> th.Tensor:
    """
    Bin masses of ``N(mean, std^2)`` on the padded ``edges`` (shape ``(d, n_bins + 1)``), shape
    ``(n, d, n_bins)``. A zero std is a point mass: all of it in the bin ``[a_i, a_{i+1})`` holding the
    mean (an end bin when the mean is outside the bounds), also when the mean lies exactly on an edge.
    """
    # F(e) = (1 + erf((e - m) / (s sqrt 2))) / 2; erf is several times faster than ndtr here, and the
    # in-place steps keep to two allocations per chunk. The clamp only avoids 0 * inf = NaN at a zero
    # std, whose rows are replaced below.
    z = edges[None, :, :] - mean[:, :, None]
    z.mul_((_SQRT_HALF / std.clamp_min(1e-300))[:, :, None]).erf_()
    probs = z[..., 1:] - z[..., :-1]
    probs.mul_(0.5).clamp_min_(0.0)
    point = std == 0.0
    if point.any():
        rows, dims = point.nonzero(as_tuple=True)
        # Number of interior edges <= mean: the index of the bin [a_i, a_{i+1}) holding the mean
        index = th.searchsorted(edges[dims, 1:-1].contiguous(), mean[rows, dims, None].contiguous(), right=True)
        probs[rows, dims] = 0.0
        probs[rows, dims, index.squeeze(-1)] = 1.0
    return probs


def _prepare_gaussian(mean: th.Tensor, std: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
    if mean.shape != std.shape or mean.dim() != 2:
        raise ValueError(f"mean and std must both have shape (n, d), got {tuple(mean.shape)} and {tuple(std.shape)}")
    return mean.detach().to("cpu", th.float64), std.detach().to("cpu", th.float64)


def gaussian_bin_probabilities(
    mean: th.Tensor, std: th.Tensor, low: Bounds, high: Bounds, n_bins: int = 1000, squashed: bool = False
) -> th.Tensor:
    """
    Bin probabilities of a clipped (or tanh-squashed) diagonal Gaussian on ``n_bins`` equal bins.

    :param mean: Shape ``(n, d)``
    :param std: Shape ``(n, d)``
    :param low: Lower bounds; in ``[-1, 1]`` when ``squashed``
    :param high: Upper bounds; in ``[-1, 1]`` when ``squashed``
    :param n_bins: Number of bins, >= 2
    :param squashed: Whether the action is ``tanh`` of the Gaussian variable
    :return: Shape ``(n, d, n_bins)``, float64; each ``(state, dim)`` row sums to 1. Where ``std`` is 0
        (a deterministic action) the whole mass is in the bin ``[a_i, a_{i+1})`` holding the mean (the
        end bins for a mean outside the bounds).
    """
    mean, std = _prepare_gaussian(mean, std)
    edges = _padded_standard_edges(low, high, n_bins, mean.shape[1], squashed)
    return _gaussian_bin_probs_chunk(mean, std, edges)


def discretized_gaussian_entropy(
    mean: th.Tensor,
    std: th.Tensor,
    low: Bounds,
    high: Bounds,
    n_bins: int = 1000,
    squashed: bool = False,
) -> th.Tensor:
    """
    Discretised entropy of a clipped (or tanh-squashed) diagonal Gaussian per state and dimension.

    Vectorised over states, dimensions and bins, in chunks of states so that the working set stays
    small (cost is linear in ``n * d * n_bins``). Computed in float64 on the CPU. A zero ``std`` (a
    deterministic action) gives exactly 0: the whole mass is in one bin, even for a mean on a bin edge.

    :param mean: Shape ``(n, d)``
    :param std: Shape ``(n, d)``
    :param low: Lower bounds (action space, or ``[-1, 1]`` when ``squashed``)
    :param high: Upper bounds
    :param n_bins: Number of bins, >= 2
    :param squashed: Whether the action is ``tanh`` of the Gaussian variable
    :return: Entropy in nats, shape ``(n, d)``; divide by ``log(n_bins)`` to normalise to [0, 1]
    """
    mean, std = _prepare_gaussian(mean, std)
    n, d = mean.shape
    edges = _padded_standard_edges(low, high, n_bins, d, squashed)
    chunk = max(1, _CHUNK_ELEMENTS // (d * (n_bins + 1)))
    out = th.empty((n, d), dtype=th.float64)
    for start in range(0, n, chunk):
        stop = min(n, start + chunk)
        probs = _gaussian_bin_probs_chunk(mean[start:stop], std[start:stop], edges)
        # -sum p log p; p = 0 is clamped to 1e-300, which contributes ~1e-297
        out[start:stop] = -(probs * probs.clamp_min(1e-300).log_()).sum(dim=-1)
    return out.add_(0.0)  # -0.0 (a single bin of mass 1) -> 0.0
