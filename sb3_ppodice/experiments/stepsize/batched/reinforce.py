"""
The REINFORCE gradient of many agents, as :class:`sb3_ppodice.reinforce.REINFORCE` computes it for one.

Per agent: ``-(1 / E) sum_episodes sum_t (G_t - b(s_t)) log pi(a_t | s_t)`` plus, with a baseline,
``vf_coef * mean_t (G_t - V(s_t))^2`` (one loss, one optimiser, as SB3's REINFORCE). Gradients come from autograd,
computed over blocks of time steps: a block is evaluated only for the agents with an episode still running in it,
and each agent's gradient is the sum of its blocks in time order. Every tensor an agent's numbers pass through has
a shape fixed by that agent alone, so its gradient is the same bit for bit whichever agents share the batch, while
a batch whose episodes end early costs only the blocks it uses.
"""

import torch as th

from sb3_ppodice.experiments.stepsize.batched.policies import Params, Policy
from sb3_ppodice.experiments.stepsize.batched.rollout import Episodes, monte_carlo_returns

__all__ = ["BLOCK_STEPS", "reinforce_gradients"]

#: Time steps per block of the gradient computation
BLOCK_STEPS = 25


def reinforce_gradients(
    policy: Policy, params: Params, episodes: Episodes, vf_coef: float = 0.5, block_steps: int = BLOCK_STEPS
) -> Params:
    """
    :param params: The parameters that collected ``episodes`` (not modified)
    :param vf_coef: Weight of the baseline's squared error (used only when ``policy.baseline``)
    :param block_steps: Time steps per block (a divisor of nothing in particular; the result does not depend on it
        beyond rounding)
    :return: The gradient of each agent's loss, same shapes as ``params``
    """
    _, n_episodes, max_steps = episodes.valid.shape
    returns = monte_carlo_returns(episodes)
    n_steps = episodes.valid.sum(dim=(1, 2)).clamp_min(1).to(th.float32)  # per agent, for the value loss mean
    grads = {key: th.zeros_like(value) for key, value in params.items()}
    for start in range(0, max_steps, block_steps):
        stop = min(max_steps, start + block_steps)
        rows = episodes.valid[:, :, start].any(dim=1).nonzero().squeeze(1)
        if rows.numel() == 0:
            break
        block = {key: value[rows].detach().requires_grad_(True) for key, value in params.items()}
        count = n_episodes * (stop - start)
        valid = episodes.valid[rows, :, start:stop].reshape(len(rows), count)
        inputs = policy.inputs(episodes.observation[rows, :, start:stop].reshape(len(rows), count, 2))
        taken = episodes.taken[rows, :, start:stop]
        taken = taken.reshape(len(rows), count, *taken.shape[3:])
        target = returns[rows, :, start:stop].reshape(len(rows), count)
        log_prob = policy.log_prob(block, inputs, taken)
        advantage = target
        loss = th.zeros(())
        if policy.baseline:
            value = policy.value(block, inputs)
            advantage = target - value.detach()
            squared = th.where(valid, (target - value) ** 2, 0.0)
            loss = loss + (vf_coef * squared / n_steps[rows, None]).sum()
        loss = loss + th.where(valid, -advantage * log_prob / n_episodes, 0.0).sum()
        loss.backward()
        for key, value in block.items():
            assert value.grad is not None
            grads[key].index_add_(0, rows, value.grad)
    return grads
