"""
The policy's own change per state, exactly: ``KL(pi_theta(.|s) || pi_old(.|s))`` from the rollout policy's
distribution parameters, kept per rollout row, and the current policy's distribution.

``divergence_estimator="chain"`` splits the visitation divergence by the chain rule of the KL divergence,

    KL(d_theta pi_theta || d_old pi_old) = KL(d_theta || d_old) + E_{s ~ d_theta} KL(pi_theta(.|s) || pi_old(.|s)),

and takes the second part from here, in closed form on the rollout's states, instead of from a discriminator
(``docs/algorithm.md``, "The chain rule"). The parameters of each SB3 action distribution:

* Gaussian families (``DiagGaussian``, ``SquashedDiagGaussian``, gSDE's per-state marginal): the mean and the standard
  deviation of the Gaussian before any tanh. A bijection of the actions leaves the KL unchanged, so the squashed
  policy's KL is its Gaussian's.
* ``Categorical``: the logits; ``MultiCategorical``: every component's logits, side by side; ``Bernoulli``: the logits.
"""

import torch as th
from stable_baselines3.common.distributions import (
    BernoulliDistribution,
    CategoricalDistribution,
    Distribution,
    MultiCategoricalDistribution,
)
from torch.distributions import Bernoulli, Categorical, Normal, kl_divergence


def distribution_params(distribution: Distribution) -> th.Tensor:
    """
    The parameters that determine ``distribution`` on each row, as one ``(n, k)`` tensor.

    :param distribution: An SB3 action distribution, after ``proba_distribution``
    :return: Shape ``(n, k)``: Gaussian ``[mean, std]``, categorical families and Bernoulli their logits
    """
    if isinstance(distribution, CategoricalDistribution):
        return distribution.distribution.logits
    if isinstance(distribution, MultiCategoricalDistribution):
        return th.cat([c.logits for c in distribution.distribution], dim=1)
    if isinstance(distribution, BernoulliDistribution):
        return distribution.distribution.logits
    normal = distribution.distribution
    if not isinstance(normal, Normal):
        raise TypeError(f"Unsupported action distribution {type(distribution).__name__}: no closed-form KL")
    n = normal.loc.shape[0]
    return th.cat([normal.loc.reshape(n, -1), normal.scale.reshape(n, -1)], dim=1)


def policy_kl(distribution: Distribution, old_params: th.Tensor) -> th.Tensor:
    """
    ``KL(pi_theta(.|s_i) || pi_old(.|s_i))`` per row, in closed form and differentiable in ``theta``.

    :param distribution: The current policy's distribution on the rows' states (carries the graph to ``theta``)
    :param old_params: :func:`distribution_params` of the rollout policy on the same states (detached)
    :return: Shape ``(n,)``
    """
    old = old_params.detach()
    if isinstance(distribution, CategoricalDistribution):
        return kl_divergence(distribution.distribution, Categorical(logits=old))
    if isinstance(distribution, MultiCategoricalDistribution):
        parts, start = [], 0
        for component in distribution.distribution:
            width = component.logits.shape[1]
            parts.append(kl_divergence(component, Categorical(logits=old[:, start : start + width])))
            start += width
        return th.stack(parts, dim=1).sum(dim=1)
    if isinstance(distribution, BernoulliDistribution):
        return kl_divergence(distribution.distribution, Bernoulli(logits=old)).sum(dim=1)
    normal = distribution.distribution
    if not isinstance(normal, Normal):
        raise TypeError(f"Unsupported action distribution {type(distribution).__name__}: no closed-form KL")
    n = normal.loc.shape[0]
    loc, scale = normal.loc.reshape(n, -1), normal.scale.reshape(n, -1)
    dim = loc.shape[1]
    return kl_divergence(Normal(loc, scale), Normal(old[:, :dim], old[:, dim:])).sum(dim=1)
