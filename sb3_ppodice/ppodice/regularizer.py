"""
Policy side of the PPO-DICE regulariser: draw ``a0 ~ pi_theta(.|s0)`` and ``a' ~ pi_theta(.|s')`` so that
the divergence estimate is differentiable in ``theta``, and turn ``dD/d(action representation)`` into a
surrogate whose gradient is ``dD/dtheta``.

* Box: reparameterisation ``a = mu + sigma * eps`` (tanh-squashed when the distribution squashes). Under gSDE
  SB3's ``sample()`` shares one noise matrix across rows; we sample the per-state marginal
  ``distribution.distribution`` instead (``ALGORITHM.md``).
* Discrete: the representation is the probability vector, so ``E_{a ~ pi}[g(s, a)]`` is exact.
* MultiDiscrete / MultiBinary: score-function estimator with a leave-one-out baseline.

The noise comes from a private ``torch.Generator``: the global torch stream, and so PPO's own sampling, is
untouched, which is what makes ``dice_lambda=0.0`` bit-identical to PPO.
"""

from typing import NamedTuple

import torch as th
from gymnasium import spaces
from stable_baselines3.common.distributions import (
    BernoulliDistribution,
    CategoricalDistribution,
    Distribution,
    MultiCategoricalDistribution,
    SquashedDiagGaussianDistribution,
    StateDependentNoiseDistribution,
)
from torch import nn

from sb3_ppodice.ppodice.divergences import leave_one_out_mean


class PolicySample(NamedTuple):
    """Actions drawn from the current policy, as the discriminator reads them."""

    rep: th.Tensor  # carries the graph to theta for pathwise (Box) and exact (Discrete) gradients
    log_prob: th.Tensor | None  # log pi(a|s) with graph, for the score-function estimator (Multi*)


def uses_score_function(action_space: spaces.Space) -> bool:
    """:return: Whether the regulariser's gradient is a score-function estimate for this action space"""
    return isinstance(action_space, (spaces.MultiDiscrete, spaces.MultiBinary))


def sample_representation(distribution: Distribution, generator: th.Generator) -> PolicySample:
    """
    Draw one action per row from ``distribution``.

    Call it right after the distribution was built: SB3 distributions are mutable objects that the next
    ``proba_distribution`` call overwrites.

    :param distribution: An SB3 action distribution
    :param generator: The private generator for the noise
    :return: :class:`PolicySample`
    """
    if isinstance(distribution, CategoricalDistribution):
        return PolicySample(distribution.distribution.probs, None)
    if isinstance(distribution, MultiCategoricalDistribution):
        cats = distribution.distribution
        picks = [th.multinomial(c.probs.detach(), 1, generator=generator).squeeze(1) for c in cats]
        rep = th.cat([nn.functional.one_hot(p, c.probs.shape[-1]).float() for p, c in zip(picks, cats)], dim=1)
        log_prob = th.stack([c.log_prob(p) for p, c in zip(picks, cats)], dim=1).sum(dim=1)
        return PolicySample(rep, log_prob)
    if isinstance(distribution, BernoulliDistribution):
        bern = distribution.distribution
        probs = bern.probs.detach()
        sample = (th.rand(probs.shape, generator=generator, device=probs.device) < probs).float()
        return PolicySample(sample, bern.log_prob(sample).sum(dim=1))
    # Gaussian families: DiagGaussian, SquashedDiagGaussian, StateDependentNoise (per-state marginal)
    normal = distribution.distribution
    assert isinstance(normal, th.distributions.Normal), f"Unsupported action distribution {type(distribution).__name__}"
    loc, scale = normal.loc, normal.scale
    eps = th.randn(loc.shape, generator=generator, device=loc.device, dtype=loc.dtype)
    action = loc + scale * eps
    squash = isinstance(distribution, SquashedDiagGaussianDistribution) or (
        isinstance(distribution, StateDependentNoiseDistribution) and distribution.bijector is not None
    )
    if squash:
        action = th.tanh(action)
    return PolicySample(action.reshape(action.shape[0], -1), None)


def regularizer_surrogate(
    sample: PolicySample, d_rep: th.Tensor | None, g: th.Tensor, d_g: th.Tensor, score_function: bool
) -> th.Tensor:
    """
    A scalar whose gradient with respect to ``theta`` is the gradient of the divergence estimate through
    this block of sampled actions (its value is not the estimate).

    :param sample: The block's sampled actions
    :param d_rep: ``dD/drep`` on the block (pathwise / exact cases)
    :param g: Discriminator outputs on the block (score-function case)
    :param d_g: ``dD/dg`` on the block (score-function case)
    :param score_function: Use the score-function estimator with a leave-one-out baseline
    """
    if score_function:
        assert sample.log_prob is not None
        coef = d_g * (g - leave_one_out_mean(g))
        return (coef.detach() * sample.log_prob).sum()
    assert d_rep is not None
    return (d_rep.detach() * sample.rep).sum()
