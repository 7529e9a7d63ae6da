"""
The REINFORCE gradient of many agents, as :class:`sb3_ppodice.stepsize.reinforce.REINFORCE` computes it for one.

Per agent: ``-(1 / E) sum_episodes sum_t (G_t - b(s_t)) log pi(a_t | s_t)`` plus, with a baseline,
``vf_coef * mean_t (G_t - V(s_t))^2`` (one loss, one optimiser, as SB3's REINFORCE). Gradients come from autograd,
computed over blocks: each agent's steps are packed at the front of its row, the row is cut into blocks of a fixed
number of steps, and a block is evaluated only for the agents with steps in it; an agent's gradient is the sum of its
blocks in order. Every tensor an agent's numbers pass through has a shape fixed by that agent alone, so its gradient
is the same bit for bit whichever agents share the batch, and padding costs at most one block per agent.
"""

import math

import torch as th

from sb3_ppodice.stepsize.batched.policies import Params, Policy
from sb3_ppodice.stepsize.batched.rollout import Episodes, monte_carlo_returns

__all__ = ["BLOCK_STEPS", "pack", "pack_steps", "reinforce_gradients"]

#: Steps per block of the gradient computation
BLOCK_STEPS = 1024


def pack(episodes: Episodes, returns: th.Tensor, block_steps: int) -> tuple[th.Tensor, ...]:
    """
    Each agent's steps moved to the front of its row, in (episode, time) order, the row padded to a multiple of
    ``block_steps``: ``(observation, taken, target, valid, lengths)`` of shapes ``(N, W, ...)`` and ``(N,)``.
    """
    n_agents = episodes.valid.shape[0]
    flat_valid = episodes.valid.reshape(n_agents, -1)
    lengths = flat_valid.sum(dim=1)
    width = max(1, math.ceil(int(lengths.max()) / block_steps)) * block_steps
    agent, column = flat_valid.nonzero(as_tuple=True)
    destination = (flat_valid.cumsum(dim=1) - 1)[agent, column]
    taken_flat = episodes.taken.reshape(n_agents, flat_valid.shape[1], *episodes.taken.shape[3:])
    observation = th.zeros((n_agents, width, 2), dtype=th.float32)
    taken = th.zeros((n_agents, width, *taken_flat.shape[2:]), dtype=taken_flat.dtype)
    target = th.zeros((n_agents, width), dtype=th.float32)
    observation[agent, destination] = episodes.observation.reshape(n_agents, -1, 2)[agent, column]
    taken[agent, destination] = taken_flat[agent, column]
    target[agent, destination] = returns.reshape(n_agents, -1)[agent, column]
    valid = th.arange(width)[None, :] < lengths[:, None]
    return observation, taken, target, valid, lengths


def pack_steps(episodes: Episodes, values: th.Tensor, width: int) -> th.Tensor:
    """
    Per-step ``values`` ``(N, E, T, ...)`` packed as :func:`pack` packs the observations: each agent's steps at the
    front of its row, in (episode, time) order, rows of ``width`` (zeros after the agent's last step).
    """
    n_agents = episodes.valid.shape[0]
    flat_valid = episodes.valid.reshape(n_agents, -1)
    agent, column = flat_valid.nonzero(as_tuple=True)
    destination = (flat_valid.cumsum(dim=1) - 1)[agent, column]
    flat = values.reshape(n_agents, flat_valid.shape[1], *values.shape[3:])
    packed = th.zeros((n_agents, width, *flat.shape[2:]), dtype=values.dtype)
    packed[agent, destination] = flat[agent, column]
    return packed


def reinforce_gradients(
    policy: Policy, params: Params, episodes: Episodes, vf_coef: float = 0.5, block_steps: int = BLOCK_STEPS
) -> Params:
    """
    :param params: The parameters that collected ``episodes`` (not modified)
    :param vf_coef: Weight of the baseline's squared error (used only when ``policy.baseline``)
    :param block_steps: Steps per block (the result depends on it only through rounding)
    :return: The gradient of each agent's loss, same shapes as ``params``
    """
    n_episodes = episodes.valid.shape[1]
    observation, taken, target, valid, lengths = pack(episodes, monte_carlo_returns(episodes), block_steps)
    n_steps = lengths.clamp_min(1).to(th.float32)  # per agent, for the value loss mean
    grads = {key: th.zeros_like(value) for key, value in params.items()}
    for start in range(0, observation.shape[1], block_steps):
        part = slice(start, start + block_steps)
        rows = (lengths > start).nonzero().squeeze(1)
        if rows.numel() == 0:
            break
        block = {key: value[rows].detach().requires_grad_(True) for key, value in params.items()}
        inputs = policy.inputs(observation[rows, part])
        log_prob = policy.log_prob(block, inputs, taken[rows, part])
        mask, returns = valid[rows, part], target[rows, part]
        advantage = returns
        loss = th.zeros(())
        if policy.baseline:
            value = policy.value(block, inputs)
            advantage = returns - value.detach()
            squared = th.where(mask, (returns - value) ** 2, 0.0)
            loss = loss + (vf_coef * squared / n_steps[rows, None]).sum()
        loss = loss + th.where(mask, -advantage * log_prob / n_episodes, 0.0).sum()
        loss.backward()
        for key, value in block.items():
            assert value.grad is not None
            grads[key].index_add_(0, rows, value.grad)
    return grads
