"""
Adam's update as tensor operations: the one implementation behind the discriminator's fast path
(:func:`sb3_ppodice.ppodice.disc_trainer.adam_step_`) and the step-size study's optimiser batched over agents
(:class:`sb3_ppodice.stepsize.batched.optim.BatchedOptimizer`). It is ``torch.optim.Adam``'s single-tensor update
without weight decay or amsgrad, bit for bit (both callers' tests compare against ``torch.optim.Adam``).
"""

import torch as th

__all__ = ["adam_update_", "bias_corrections"]


def bias_corrections(step: float | th.Tensor, betas: tuple[float, float]) -> tuple[float | th.Tensor, float | th.Tensor]:
    """
    :param step: The step count after this step: a number (python floats, as ``torch.optim.Adam``), or one count per
        agent (a tensor; float64 then)
    :return: ``(1 - beta1^step, sqrt(1 - beta2^step))``
    """
    beta1, beta2 = betas
    if isinstance(step, th.Tensor):
        step = step.to(th.float64)
        return 1 - th.pow(beta1, step), (1 - th.pow(beta2, step)).sqrt()
    return 1 - beta1**step, (1 - beta2**step) ** 0.5


def adam_update_(
    param: th.Tensor,
    grad: th.Tensor,
    exp_avg: th.Tensor,
    exp_avg_sq: th.Tensor,
    rate: float | th.Tensor,
    correction2_sqrt: float | th.Tensor,
    betas: tuple[float, float],
    eps: float,
) -> None:
    """
    One Adam update in place: the moments, then ``param -= rate * exp_avg / (sqrt(exp_avg_sq) / correction2_sqrt +
    eps)``.

    :param rate: The learning rate over ``1 - beta1^step``: a number, or a tensor that broadcasts against ``param``
        (one rate per agent, float32)
    :param correction2_sqrt: ``sqrt(1 - beta2^step)``: a number, or a tensor that broadcasts against ``param``
    """
    beta1, beta2 = betas
    exp_avg.lerp_(grad, 1.0 - beta1)
    exp_avg_sq.mul_(beta2).addcmul_(grad, grad, value=1.0 - beta2)
    denominator = (exp_avg_sq.sqrt() / correction2_sqrt).add_(eps)
    if isinstance(rate, th.Tensor):
        param.sub_(rate * (exp_avg / denominator))
    else:
        param.addcdiv_(exp_avg, denominator, value=-rate)
