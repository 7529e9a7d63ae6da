"""
PPO on the batched engine, as SB3's ``PPO.train`` updates one agent: the study's settings are ``E`` whole episodes
per iteration, GAE with ``lambda = 1`` and ``gamma = 1`` (advantage = Monte-Carlo return - V, bootstrapped with V
at a time-limit truncation, as SB3's rollout collection does), 10 epochs of minibatches of 64 steps, clip 0.2,
advantages normalised per minibatch, value loss weight 0.5, gradient norm clipped at 0.5, no entropy bonus.

Each agent shuffles its own steps every epoch with its own generator and has ``ceil(L / 64)`` minibatches (the
last one partial, as SB3's buffer yields it); minibatch ``j`` updates only the agents that have it, so each agent's
optimiser counts its own steps. Every tensor an agent's numbers pass through has a shape fixed by that agent
alone, as in :mod:`~.reinforce`.
"""

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import torch as th

from sb3_ppodice.stepsize.batched.optim import BatchedOptimizer, clip_grad_norms
from sb3_ppodice.stepsize.batched.policies import Params, Policy
from sb3_ppodice.stepsize.batched.reinforce import pack, pack_steps
from sb3_ppodice.stepsize.batched.rollout import Episodes, monte_carlo_returns, take_steps

if TYPE_CHECKING:
    from sb3_ppodice.stepsize.batched.dice import DiceLog, DiceRegularizer

__all__ = ["PPOSettings", "ppo_update"]

_EVAL_BLOCK = 1024  # steps per block of the no-grad pass that records old log-probabilities and values


@dataclass(frozen=True)
class PPOSettings:
    """
    SB3's PPO arguments the update uses (defaults: the study's, which are SB3's but for ``n_epochs``).

    ``ent_coef`` adds SB3's entropy loss, ``-ent_coef * mean(H(pi(. | s)))`` over the minibatch, with the exact
    entropy of the softmax policy. The squashed Gaussian has no closed-form entropy (SB3 then uses ``-log pi(a | s)``);
    it is not supported here, and a non-zero ``ent_coef`` with it is refused by :func:`ppo_update`.
    """

    n_epochs: int = 10
    batch_size: int = 64
    clip_range: float = 0.2
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    normalize_advantage: bool = True
    ent_coef: float = 0.0


def _targets(policy: Policy, params: Params, episodes: Episodes) -> th.Tensor:
    """``G_t`` (gamma = 1) plus, for episodes cut by the step limit, ``V`` of the observation after their last step"""
    returns = monte_carlo_returns(episodes)
    assert episodes.terminated is not None and episodes.final_observation is not None
    truncated = episodes.valid[..., -1] & ~episodes.terminated
    if truncated.any():
        with th.no_grad():
            bootstrap = policy.value(params, policy.inputs(episodes.final_observation))
        returns = returns + th.where(truncated[..., None] & episodes.valid, bootstrap[..., None], 0.0)
    return returns


def _in_blocks(n_columns: int, block: int) -> list[slice]:
    return [slice(start, start + block) for start in range(0, n_columns, block)]


def _normalised(adv: th.Tensor, mask: th.Tensor, count: th.Tensor) -> th.Tensor:
    """SB3's advantage normalisation per agent over its minibatch rows (none for a minibatch of one step)"""
    mean = th.where(mask, adv, 0.0).sum(dim=1, keepdim=True) / count[:, None]
    spread = th.where(mask, (adv - mean) ** 2, 0.0).sum(dim=1, keepdim=True) / (count[:, None] - 1).clamp_min(1)
    normalised = (adv - mean) / (spread.sqrt() + 1e-8)
    return th.where((count > 1)[:, None], normalised, adv)


def _epoch_order(
    by_length: th.Tensor, lengths: th.Tensor, width: int, generators: Sequence[th.Generator], replay: th.Tensor | None
) -> th.Tensor:
    """Each agent's shuffle of its own steps for one epoch ``(N, W)``, from its generator (or ``replay``, for tests)"""
    order = th.zeros((len(lengths), width), dtype=th.int64)
    for slot, agent in enumerate(by_length.tolist()):
        length = int(lengths[slot])
        if replay is not None:
            order[slot, :length] = replay[agent, :length]
        else:
            order[slot, :length] = th.randperm(length, generator=generators[slot])
    return order


def ppo_update(
    policy: Policy,
    params: Params,
    optimizer: BatchedOptimizer,
    episodes: Episodes,
    generators: Sequence[th.Generator],
    settings: PPOSettings | None = None,
    orders: Sequence[th.Tensor] | None = None,
    regularizer: "DiceRegularizer | None" = None,
) -> "DiceLog | None":
    """
    Update every agent's parameters in place from its episodes.

    :param generators: Each agent's generator (draws the epoch shuffles)
    :param orders: For tests: the shuffles to use instead, one ``(N, L_max)`` tensor per epoch
    :param regularizer: PPODICE's hooks (:class:`~.dice.DiceRegularizer`): its discriminator steps and its term in
        each minibatch's loss; None is PPO
    :return: The regulariser's numbers of this update (None without one)
    """
    settings = settings or PPOSettings()
    if not policy.baseline:
        raise ValueError("PPO needs a value function: build the Policy with baseline=True")
    if settings.ent_coef != 0 and not policy.discrete:
        raise ValueError(f"ent_coef={settings.ent_coef!r}: the entropy bonus is implemented for the softmax policy only")
    batch = settings.batch_size
    # rows padded to a multiple of the evaluation block, so that every block has the same shape whatever the batch
    observation, taken, target, _, lengths = pack(episodes, _targets(policy, params, episodes), _EVAL_BLOCK)
    # agents by decreasing number of steps, so that the agents having minibatch j are a prefix (views, no copies)
    by_length = th.argsort(lengths, descending=True, stable=True)
    restore = th.argsort(by_length)
    observation, taken, target, lengths = observation[by_length], taken[by_length], target[by_length], lengths[by_length]
    work = {key: value[by_length] for key, value in params.items()}
    optimizer.permute(by_length)
    ordered_generators = [generators[i] for i in by_length.tolist()]
    n_agents, width = observation.shape[:2]
    old_log_prob = th.empty((n_agents, width))
    old_value = th.empty((n_agents, width))
    with th.no_grad():
        for part in _in_blocks(width, _EVAL_BLOCK):
            inputs = policy.inputs(observation[:, part])
            old_log_prob[:, part] = policy.log_prob(work, inputs, taken[:, part])
            old_value[:, part] = policy.value(work, inputs)
    advantage = target - old_value
    if regularizer is not None:
        from sb3_ppodice.stepsize.batched.dice import next_observations

        next_observation = pack_steps(episodes, next_observations(episodes), width)[by_length]
        regularizer.start(work, observation, taken, next_observation, lengths, by_length, optimizer.step_sizes)
    positions = th.arange(batch)
    for epoch in range(settings.n_epochs):
        order = _epoch_order(by_length, lengths, width, ordered_generators, None if orders is None else orders[epoch])
        for start in range(0, width, batch):
            count_rows = int((lengths > start).sum())
            if count_rows == 0:
                break
            rows = slice(0, count_rows)
            flat = (th.arange(count_rows)[:, None] * width + order[rows, start : start + batch]).reshape(-1)
            mask = (start + positions)[None, :] < lengths[rows, None]
            count = mask.sum(dim=1).to(th.float32)
            shape = (count_rows, batch)

            leaf = {key: value[rows].detach().requires_grad_(True) for key, value in work.items()}
            inputs = policy.inputs(take_steps(observation, flat, shape))
            entropy_term: th.Tensor | float = 0.0
            logits = policy.head(leaf, inputs)
            if settings.ent_coef != 0:  # SB3: ent_coef * -mean(entropy), the exact entropy of each softmax
                log_prob, entropy = policy.log_prob_and_entropy(leaf, inputs, take_steps(taken, flat, shape), logits)
                entropy_term = -settings.ent_coef * th.where(mask, entropy, 0.0).sum(dim=1) / count
            else:
                log_prob = policy.log_prob(leaf, inputs, take_steps(taken, flat, shape), logits)
            value = policy.value(leaf, inputs)
            extra = None
            if regularizer is not None:  # its discriminator steps come first, as in PPODICE.train
                extra = regularizer.minibatch(leaf, rows, flat, shape, mask, count, inputs, logits)
            adv = take_steps(advantage, flat, shape)
            if settings.normalize_advantage:
                adv = _normalised(adv, mask, count)
            ratio = th.exp(log_prob - take_steps(old_log_prob, flat, shape))
            clipped = th.clamp(ratio, 1 - settings.clip_range, 1 + settings.clip_range)
            surrogate = th.min(adv * ratio, adv * clipped)
            policy_loss = -th.where(mask, surrogate, 0.0).sum(dim=1) / count
            value_loss = th.where(mask, (take_steps(target, flat, shape) - value) ** 2, 0.0).sum(dim=1) / count
            loss = policy_loss + entropy_term + settings.vf_coef * value_loss
            if extra is not None:
                loss = loss + extra
            loss.sum().backward()
            grads = {key: tensor.grad for key, tensor in leaf.items() if tensor.grad is not None}
            optimizer.step_rows(work, clip_grad_norms(grads, settings.max_grad_norm), rows)
    log = None if regularizer is None else regularizer.finish(work)
    optimizer.permute(restore)
    for key, value in work.items():
        params[key].copy_(value[restore])
    return log
