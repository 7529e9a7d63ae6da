"""
Pure functions for the PPO-DICE divergence estimators and the adaptive lambda.

Notation (paper, section 3 and ``ALGORITHM.md``): ``g0 = g(s0, a0)`` with ``a0 ~ pi_theta(.|s0)``,
``g = g(s, a)`` for the stored state-action pairs of the old policy and ``g_next = g(s', a')``
with ``a' ~ pi_theta(.|s')``. The residual is ``r = g - gamma * g_next``.

* KL, Donsker-Varadhan form: ``D = (1 - gamma) * mean(g0) - log mean exp(r)``
* Pearson chi-square, ``phi*(y) = y + y^2 / 4``: ``D = (1 - gamma) * mean(g0) - mean(r + r^2 / 4)``

Both are lower bounds maximised by the discriminator ``g`` and minimised (through ``a0`` and ``a'``)
by the policy. Every function here takes tensors and returns tensors; nothing holds state.
"""

import math
from typing import Literal, NamedTuple

import torch as th

DivergenceName = Literal["kl", "chi2"]
DIVERGENCES: tuple[str, ...] = ("kl", "chi2")


class DivergenceGrads(NamedTuple):
    """The estimate and its analytic gradient with respect to each block of discriminator outputs."""

    estimate: th.Tensor
    d_g0: th.Tensor
    d_g: th.Tensor
    d_g_next: th.Tensor


def logmeanexp(x: th.Tensor) -> th.Tensor:
    """
    Numerically stable ``log(mean(exp(x)))`` over all elements.

    :param x: Any tensor
    :return: A scalar tensor
    """
    return th.logsumexp(x.flatten(), dim=0) - math.log(x.numel())


def kl_dv_estimate(g0: th.Tensor, g: th.Tensor, g_next: th.Tensor, gamma: float) -> th.Tensor:
    """
    Donsker-Varadhan lower bound on ``KL(d^theta || d^old)`` (paper eq. 9, DualDICE change of variables).

    :param g0: Discriminator outputs on ``(s0, a0)``, shape ``(n0,)``
    :param g: Discriminator outputs on the stored ``(s, a)``, shape ``(n,)``
    :param g_next: Discriminator outputs on ``(s', a')``, shape ``(n,)``
    :param gamma: Discount factor
    :return: Scalar estimate
    """
    return (1.0 - gamma) * g0.mean() - logmeanexp(g - gamma * g_next)


def chi2_estimate(g0: th.Tensor, g: th.Tensor, g_next: th.Tensor, gamma: float) -> th.Tensor:
    """
    Variational lower bound on the Pearson chi-square divergence, with ``phi*(y) = y + y^2 / 4``.

    :param g0: Discriminator outputs on ``(s0, a0)``, shape ``(n0,)``
    :param g: Discriminator outputs on the stored ``(s, a)``, shape ``(n,)``
    :param g_next: Discriminator outputs on ``(s', a')``, shape ``(n,)``
    :param gamma: Discount factor
    :return: Scalar estimate
    """
    r = g - gamma * g_next
    return (1.0 - gamma) * g0.mean() - (r + 0.25 * r * r).mean()


def divergence_estimate(kind: str, g0: th.Tensor, g: th.Tensor, g_next: th.Tensor, gamma: float) -> th.Tensor:
    """
    Dispatch to :func:`kl_dv_estimate` or :func:`chi2_estimate`.

    :param kind: ``"kl"`` or ``"chi2"``
    :return: Scalar estimate (differentiable with autograd)
    """
    if kind == "kl":
        return kl_dv_estimate(g0, g, g_next, gamma)
    if kind == "chi2":
        return chi2_estimate(g0, g, g_next, gamma)
    raise ValueError(f"Unknown divergence {kind!r}, expected one of {DIVERGENCES}")


def residual_weights(kind: str, r: th.Tensor) -> th.Tensor:
    """
    ``w_i = -dD/dr_i``: how much each residual pulls on the estimate.

    For KL these are the Donsker-Varadhan softmax weights ``softmax(r)`` (treated as constants for the
    policy gradient, as the authors do; the gradient is identical). For chi-square ``(1 + r_i / 2) / n``.

    :param kind: ``"kl"`` or ``"chi2"``
    :param r: Residuals ``g - gamma * g_next``, shape ``(n,)``
    :return: Weights, shape ``(n,)``
    """
    if kind == "kl":
        return th.softmax(r, dim=0)
    if kind == "chi2":
        return (1.0 + 0.5 * r) / r.numel()
    raise ValueError(f"Unknown divergence {kind!r}, expected one of {DIVERGENCES}")


def divergence_with_grads(kind: str, g0: th.Tensor, g: th.Tensor, g_next: th.Tensor, gamma: float) -> DivergenceGrads:
    """
    The estimate together with its exact gradient with respect to ``g0``, ``g`` and ``g_next``.

    Used by the hand-written discriminator step (which back-propagates ``-dD/dg`` through the network)
    and by the policy regulariser (which chains ``dD/dg`` to the sampled actions). Computes the estimate
    and the weights from the same intermediates; ``tests/test_divergences.py`` checks both against autograd.

    :return: :class:`DivergenceGrads`
    """
    r = g - gamma * g_next
    if kind == "kl":
        lse = th.logsumexp(r, dim=0)
        w = th.exp(r - lse)
        estimate = (1.0 - gamma) * g0.mean() - (lse - math.log(r.numel()))
    elif kind == "chi2":
        w = (1.0 + 0.5 * r) / r.numel()
        estimate = (1.0 - gamma) * g0.mean() - (r + 0.25 * r * r).mean()
    else:
        raise ValueError(f"Unknown divergence {kind!r}, expected one of {DIVERGENCES}")
    d_g0 = th.full_like(g0, (1.0 - gamma) / g0.numel())
    return DivergenceGrads(estimate, d_g0, -w, gamma * w)


def adaptive_lambda(advantages: th.Tensor, quantile: float = 0.9) -> th.Tensor:
    """
    The paper's stand-in for ``max |A|`` (Lemma 3.1): the ``quantile`` of ``|A_hat|`` over the minibatch.

    Fixes the authors' bug (``torch.sort`` on an ``[n, 1]`` tensor sorted nothing, so lambda was the
    ``|A_hat|`` of one random transition).

    :param advantages: Advantages exactly as they enter the clipped loss (normalised if PPO normalises them)
    :param quantile: In ``(0, 1]``
    :return: A detached scalar tensor
    """
    # torch.quantile's "linear" rule (numpy's default) on a sorted copy: ~4x cheaper than torch.quantile on a minibatch
    values = th.sort(advantages.detach().abs().flatten()).values
    position = quantile * (values.numel() - 1)
    low = math.floor(position)
    high = min(low + 1, values.numel() - 1)
    return values[low] + (position - low) * (values[high] - values[low])


def leave_one_out_mean(x: th.Tensor) -> th.Tensor:
    """
    ``b_i = (sum_j x_j - x_i) / (n - 1)``: an unbiased per-sample baseline for score-function gradients.

    :param x: Shape ``(n,)`` with ``n >= 2``
    :return: Shape ``(n,)``
    """
    n = x.numel()
    if n < 2:
        return th.zeros_like(x)
    return (x.sum() - x) / (n - 1)
