"""
Pure functions for the PPO-DICE divergence estimators and the adaptive lambda.

Notation (paper, section 3 and ``docs/algorithm.md``): ``g0 = g(s0, a0)`` with ``a0 ~ pi_theta(.|s0)``,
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


def divergence_with_grads(kind: str, g0: th.Tensor, g: th.Tensor, g_next: th.Tensor, gamma: float) -> DivergenceGrads:
    """
    The estimate together with its exact gradient with respect to ``g0``, ``g`` and ``g_next``.

    Used by the hand-written discriminator step (which back-propagates ``-dD/dg`` through the network)
    and by the policy regulariser (which chains ``dD/dg`` to the sampled actions). Computes the estimate
    and the weights from the same intermediates; ``tests/ppodice/test_divergences.py`` checks both against autograd.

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


def effective_share(weights: th.Tensor) -> float:
    """
    How many stored transitions carry the estimate: Kish's effective sample size ``(sum |w|)^2 / sum w^2`` of the
    rows' weights in its gradient, as a fraction of the ``n`` rows. Pass ``DivergenceGrads.d_g`` of
    :func:`divergence_with_grads` (KL: ``-softmax(r)``; chi2: ``-(1 + r / 2) / n``). It is 1 when every row counts the
    same and ``1 / n`` when one row carries it all.

    A KL estimate whose fraction is small is a log-mean-exp ruled by a few residuals: typically the discriminator's
    output on a rare state (the reset state after a termination, on a run whose episodes have grown long) has drifted
    far from the rest, and the estimate says more about that drift than about the policy (docs/defaults.md,
    "Calibration: the estimate on rare states").

    :param weights: The rows' weights, shape ``(n,)``
    :return: A fraction in ``[1 / n, 1]``; NaN when every weight is 0 (chi2 with every residual at -2)
    """
    w = weights.abs()
    total = float(w.sum())
    if total <= 0.0:
        return float("nan")
    return total * total / float((w * w).sum()) / w.numel()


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


def target_lambda_update(
    lam: float, divergence: float, target: float, bounds: tuple[float, float] = (1e-3, 1e3), tolerance: float = 1.5
) -> float:
    """
    The target-divergence lambda between updates, PPO's adaptive-KL rule for beta (Schulman et al. 2017, section 4)
    applied to the visitation divergence: double lambda when the update's estimate is above ``tolerance * target``,
    halve it when below ``target / tolerance``, keep it otherwise; clamp to ``bounds``.

    A NaN estimate (a non-finite discriminator output) leaves lambda unchanged.

    :param lam: Lambda of the update that produced ``divergence``
    :param divergence: The divergence estimate after that update
    :param target: The divergence to hold, ``> 0``
    :param bounds: ``(lowest, highest)`` lambda
    :param tolerance: The band ``[target / tolerance, target * tolerance]`` in which lambda does not move
    :return: Lambda for the next update
    """
    if divergence > tolerance * target:
        lam *= 2.0
    elif divergence < target / tolerance:
        lam /= 2.0
    return float(min(max(lam, bounds[0]), bounds[1]))


def logsumexp_without_each(x: th.Tensor) -> th.Tensor:
    """
    ``log(sum_{j != i} e^{x_j})`` for every ``i``, in O(n) and without cancellation: for every row but the
    largest, ``S - e^{x_i} >= e^{max x}``, so ``log S + log1p(-w_i)`` is accurate; the largest is summed directly.

    :param x: Shape ``(n,)``
    :return: Shape ``(n,)`` (``-inf`` where nothing is left, e.g. ``n = 1``)
    """
    log_s = th.logsumexp(x, dim=0)
    out = log_s + th.log1p(-th.exp(x - log_s).clamp(max=1.0))
    top = int(th.argmax(x))
    rest = th.cat([x[:top], x[top + 1 :]])
    out[top] = th.logsumexp(rest, dim=0) if rest.numel() else -math.inf
    return out


class SwapCoefficients(NamedTuple):
    """Per-row score-function coefficients of the estimate for the ``a0`` and the ``a'`` block."""

    coef0: th.Tensor
    coef_next: th.Tensor


def swap_coefficients(
    kind: str,
    g0: th.Tensor,
    g: th.Tensor,
    g_next: th.Tensor,
    g0_swap: th.Tensor,
    g_next_swap: th.Tensor,
    gamma: float,
) -> SwapCoefficients:
    """
    Score-function coefficients for ``grad_theta E_{a0, a' ~ pi_theta}[D_hat]`` with a swap baseline.

    Row ``i``'s coefficient is ``D_hat(a) - D_hat(a_{-i}, a~_i)``: the change of the *whole* estimate when that
    row's sampled action is replaced by an independent redraw ``a~_i`` from the same distribution. The
    baseline does not depend on ``a_i``, so ``sum_i coef_i * grad log pi(a_i|s_i)`` is an unbiased gradient
    even though the Donsker-Varadhan log-mean-exp couples the rows (treating its softmax weights as constants
    is not: ``docs/algorithm.md``).

    * ``a0`` block (both divergences): ``(1 - gamma) * (g0_i - g0~_i) / n0``.
    * ``a'`` block, KL: ``log(S - e^{r_i} + e^{r~_i}) - log S`` with ``S = sum_j e^{r_j}``, in O(n) and float64
      (:func:`logsumexp_without_each`: no cancellation when one row dominates).
    * ``a'`` block, chi-square (separable): ``-(phi*(r_i) - phi*(r~_i)) / n``, ``phi*(y) = y + y^2 / 4``.

    :param kind: ``"kl"`` or ``"chi2"``
    :param g0: ``g(s0, a0)``, shape ``(n0,)``
    :param g: ``g(s, a)`` on the stored pairs, shape ``(n,)``
    :param g_next: ``g(s', a')``, shape ``(n,)``
    :param g0_swap: ``g(s0, a0~)`` at the redrawn actions, shape ``(n0,)``
    :param g_next_swap: ``g(s', a'~)`` at the redrawn actions, shape ``(n,)``
    :param gamma: Discount factor
    :return: :class:`SwapCoefficients` (detached, in the dtype of ``g``)
    """
    with th.no_grad():
        coef0 = (1.0 - gamma) * (g0 - g0_swap) / g0.numel()
        r = g - gamma * g_next
        r_swap = g - gamma * g_next_swap
        if kind == "kl":
            r64 = r.double()
            log_s = th.logsumexp(r64, dim=0)
            coef_next = (th.logaddexp(logsumexp_without_each(r64), r_swap.double()) - log_s).to(g.dtype)
        elif kind == "chi2":
            coef_next = -((r + 0.25 * r * r) - (r_swap + 0.25 * r_swap * r_swap)) / r.numel()
        else:
            raise ValueError(f"Unknown divergence {kind!r}, expected one of {DIVERGENCES}")
    return SwapCoefficients(coef0, coef_next)
