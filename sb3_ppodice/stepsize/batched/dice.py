"""
PPODICE's regulariser on the batched engine: one discriminator per agent, trained and used as
:class:`sb3_ppodice.PPODICE` trains and uses its own for a Discrete action space.

Per agent the discriminator ``g(s, .)`` has one output per move (the Q-style head) and reads what the policy reads:
the tile coding (linear panels: by default linear in the tiles, ``hidden=()``) or the position (MLP panels: by
default 2 x 32 ReLU). The expectations over the current policy's actions are exact sums over the 9 moves, so nothing
is sampled: ``g(s0, pi) = sum_a pi(a | s0) g(s0, a)``. With the Donsker-Varadhan form of the KL, per agent and batch
of rows (each row a stored step ``(s, a, s')``, its ``s`` serving as ``s0`` too, PPODICE's ``initial_states="rollout"``)

    ``D = (1 - gamma) mean g(s, pi) - log mean exp(g(s, a) - gamma g(s', pi))``.

One update (:func:`~.ppo.ppo_update` with a :class:`DiceRegularizer`) follows ``PPODICE.train``:

1. the health pass on the fresh episodes (the held-out estimate, the active units) and the recycling of dormant
   units (ReDo), each agent drawing fresh weights from a generator of its own;
2. per minibatch, ``K`` discriminator steps on ``-D`` (orthogonality penalty, gradient-norm clip, Adam with
   ``eps=1e-5``), then the policy's loss gains ``lambda * D``, whose gradient reaches the policy through ``pi`` in
   ``g(s, pi)`` and ``g(s', pi)``;
3. after the epochs, ``D`` over the whole iteration with the updated policy sets the next ``lambda`` (target mode).

The discriminator's learning rate is ``disc_lr_factor="auto"``'s: ``c * lr`` with ``c = budget / (lr * n_epochs *
n_minibatches * K)``, so it does not depend on the agent's step size; ``n_minibatches`` is the agent's own
``ceil(L / 64)`` for the ``L`` steps of its iteration (PPODICE with ``n_steps = L``). The PPO part keeps the study's
``gamma = 1``; the divergence has its own discount (PPODICE's ``disc_gamma``). Episode ends are PPODICE's: after a
goal, ``s'`` is the start state (the process continues from a reset); after the step limit, the true next state.

:mod:`~.chain` builds the chain rule's estimate on the same pieces. Every tensor an agent's numbers pass through has
a shape fixed by that agent alone (as in :mod:`~.ppo`), and the discriminator draws nothing from the agents' own
generators: agents stay independent, and a fixed ``lambda = 0`` leaves every policy update bit-identical to the
engine's PPO.
"""

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch as th
from torch.nn import functional as F

from sb3_ppodice.ppodice.settings import TARGET_LAMBDA_BOUNDS, TARGET_LAMBDA_INIT
from sb3_ppodice.stepsize.batched.dice_settings import N_MOVES, DiceLog, DiceSettings
from sb3_ppodice.stepsize.batched.optim import BatchedOptimizer, clip_grad_norms
from sb3_ppodice.stepsize.batched.policies import Params, Policy, TileSum
from sb3_ppodice.stepsize.batched.rollout import Episodes, take_steps
from sb3_ppodice.stepsize.envs.two_goal import START

__all__ = [
    "PASS_BLOCK",
    "DiceLog",
    "DiceRegularizer",
    "DiceSettings",
    "DiceState",
    "disc_init",
    "masked_estimate",
    "next_observations",
    "outputs_on_both",
]

PASS_BLOCK = 1024  # steps per block of the whole-iteration passes (health, the estimate after the update)


def _shapes(policy: Policy, hidden: tuple[int, ...], n_outputs: int) -> list[tuple[int, int]]:
    n_in = policy.tiles.n_features if policy.approximator == "linear" else 2
    sizes = [n_in, *hidden, n_outputs]
    return list(itertools.pairwise(sizes))


def disc_init(policy: Policy, hidden: tuple[int, ...], generator: th.Generator, n_outputs: int = N_MOVES) -> Params:
    """
    One agent's discriminator, initialised as PPODICE's: orthogonal weights with gain ``sqrt(2)`` (hidden) and 1
    (output), zero biases; weights stored ``(in, out)`` like the engine's policies.

    :param n_outputs: One per move (the joint estimate's Q-style head) or 1 (the chain rule's ``g(s)``)
    """
    shapes = _shapes(policy, hidden, n_outputs)
    params: Params = {}
    for index, (n_in, n_out) in enumerate(shapes):
        weight = th.empty(n_out, n_in)
        th.nn.init.orthogonal_(weight, gain=math.sqrt(2) if index < len(shapes) - 1 else 1.0, generator=generator)
        params[f"w{index}"] = weight.T.contiguous()
        params[f"b{index}"] = th.zeros(n_out)
    return params


def _forward(policy: Policy, disc: Params, inputs: th.Tensor) -> list[th.Tensor]:
    """
    :param inputs: What the policy reads: tile indices ``(N, B, n_tilings)`` or positions ``(N, B, 2)``
    :return: ``[h_1, ..., h_L, out]`` with ``out`` ``(N, B, n_outputs)``: 9, or 1 for the chain rule (each ``h`` after
        its ReLU)
    """
    n_layers = len(disc) // 2
    acts: list[th.Tensor] = []
    for index in range(n_layers):
        weight, bias = disc[f"w{index}"], disc[f"b{index}"]
        if index == 0 and policy.approximator == "linear":
            n_agents, n_features, width = weight.shape
            offset = (th.arange(n_agents) * n_features).view(n_agents, 1, 1)
            rows = (inputs + offset).reshape(-1, inputs.shape[-1])
            x = TileSum.apply(weight.reshape(n_agents * n_features, width), rows).view(*inputs.shape[:-1], width)
            x = x + bias[:, None, :]
        elif weight.shape[-1] == 1:  # the chain rule's g(s): a batched matmul with one column depends on N
            x = ((inputs if index == 0 else acts[-1]) * weight[:, None, :, 0]).sum(dim=-1, keepdim=True) + bias[:, None, :]
        else:
            x = th.baddbmm(bias[:, None, :], inputs if index == 0 else acts[-1], weight)
        acts.append(th.relu(x) if index < n_layers - 1 else x)
    return acts


def outputs_on_both(policy: Policy, disc: Params, inputs: th.Tensor, inputs_next: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
    """``g(s, .)`` and ``g(s', .)`` from one pass over ``s`` and ``s'`` stacked along the rows (as PPODICE stacks its
    blocks): ``(N, B, n_outputs)`` each"""
    out = _forward(policy, disc, th.cat([inputs, inputs_next], dim=1))[-1]
    return out[:, : inputs.shape[1]], out[:, inputs.shape[1] :]


def masked_estimate(
    g0: th.Tensor, g: th.Tensor, g_next: th.Tensor, mask: th.Tensor, count: th.Tensor, gamma: float
) -> tuple[th.Tensor, th.Tensor]:
    """
    The Donsker-Varadhan estimate per agent over the rows ``mask`` and the softmax weights of ``r`` there.

    :return: ``(D (N,), w (N, B))``
    """
    r = th.where(mask, g - gamma * g_next, -math.inf)
    lse = th.logsumexp(r, dim=1)
    w = th.where(mask, th.exp(r - lse[:, None]), 0.0)
    first = th.where(mask, g0, 0.0).sum(dim=1) / count
    return (1.0 - gamma) * first - (lse - count.log()), w


def _estimate_in_blocks(g0: th.Tensor, g: th.Tensor, g_next: th.Tensor, lengths: th.Tensor, gamma: float) -> th.Tensor:
    """
    :func:`masked_estimate` over each agent's first ``lengths`` columns of ``(N, W)`` arrays, reduced block by block: a
    block of padding adds exactly nothing, so an agent's estimate does not depend on ``W`` (the longest agent's).
    """
    n_agents, width = g.shape
    lse = th.full((n_agents,), -math.inf)
    first = th.zeros(n_agents)
    for start in range(0, width, PASS_BLOCK):
        part = slice(start, start + PASS_BLOCK)
        mask = (start + th.arange(g[:, part].shape[1]))[None, :] < lengths[:, None]
        lse = th.logaddexp(lse, th.logsumexp(th.where(mask, g[:, part] - gamma * g_next[:, part], -math.inf), dim=1))
        first = first + th.where(mask, g0[:, part], 0.0).sum(dim=1)
    count = lengths.to(th.float32)
    return (1.0 - gamma) * first / count - (lse - count.log())


def next_observations(episodes: Episodes) -> th.Tensor:
    """
    ``s'`` of every step, ``(N, E, T, 2)`` float32: the next step's observation within an episode; after a goal the
    start state (PPODICE's continuing process); after the step limit the observation after the last step.
    """
    observation = episodes.observation
    assert episodes.terminated is not None and episodes.final_observation is not None
    following = th.zeros_like(observation)
    following[:, :, :-1] = observation[:, :, 1:]
    last = episodes.valid & ~th.cat([episodes.valid[..., 1:], th.zeros_like(episodes.valid[..., :1])], dim=-1)
    start = th.tensor(START, dtype=th.float64).to(th.float32)
    end = th.where(episodes.terminated[..., None], start, episodes.final_observation)  # (N, E, 2)
    return th.where(last[..., None], end[:, :, None, :], following)


@dataclass
class DiceState:
    """
    What PPODICE adds to each agent's state, rows in the panel's agent order.

    :param disc: The discriminators' parameters
    :param optimizer: Their Adam (per-agent step counts; step sizes set per iteration)
    :param lam: The target mode's lambda per agent, float64 ``(N,)``
    :param generators: Per agent, the generator of the recycled units' fresh weights
    """

    disc: Params
    optimizer: BatchedOptimizer
    lam: th.Tensor
    generators: list[th.Generator]

    def keep(self, rows: th.Tensor) -> None:
        """Keep the agents ``rows`` only, in that order."""
        self.disc = {key: value[rows] for key, value in self.disc.items()}
        self.optimizer.keep(rows)
        self.lam = self.lam[rows]
        self.generators = [self.generators[i] for i in rows.tolist()]

    @classmethod
    def start(cls, policy: Policy, settings: DiceSettings, seeds: Sequence[int]) -> "DiceState":
        """
        Fresh discriminators for agents with the given seeds. Each agent's discriminator and recycling draw from a
        generator seeded by ``SeedSequence([seed, 1])``, never from the agent's own.
        """
        hidden = settings.layers(policy)
        generators = [th.Generator().manual_seed(_dice_seed(seed)) for seed in seeds]
        per_agent = [disc_init(policy, hidden, generator, settings.n_outputs) for generator in generators]
        disc = {key: th.stack([agent[key] for agent in per_agent]) for key in per_agent[0]}
        optimizer = BatchedOptimizer("adam", th.zeros(len(seeds), dtype=th.float64), disc)
        first = TARGET_LAMBDA_INIT if isinstance(settings.dice_lambda, str) else float(settings.dice_lambda)
        lam = th.full((len(seeds),), first, dtype=th.float64)
        return cls(disc, optimizer, lam, generators)


def _dice_seed(seed: int) -> int:
    return int(np.random.SeedSequence([int(seed), 1]).generate_state(1)[0])


class DiceRegularizer:
    """
    The hooks :func:`~.ppo.ppo_update` calls (see the module's docstring). Built per update; it works on the
    update's agent order (agents by decreasing number of steps) between :meth:`start` and :meth:`finish`.

    :param policy: The agents' policy family (softmax)
    :param state: The agents' discriminators, in the order of the update's ``params``
    :param settings: PPODICE's settings
    :param n_epochs: PPO's epochs (for the step budget)
    :param batch_size: PPO's minibatch size
    """

    def __init__(self, policy: Policy, state: DiceState, settings: DiceSettings, n_epochs: int, batch_size: int) -> None:
        if not policy.discrete:
            raise ValueError("PPODICE on the batched engine is implemented for the softmax policy only")
        self.policy, self.state, self.settings = policy, state, settings
        self.n_epochs, self.batch_size = n_epochs, batch_size
        self.fixed_zero = not isinstance(settings.dice_lambda, str) and float(settings.dice_lambda) == 0.0
        self.log: DiceLog | None = None
        self._sums = th.zeros(0, dtype=th.float64)
        self._counts = th.zeros(0, dtype=th.float64)

    # ----- the update's frame -----------------------------------------------------------------------------------
    def start(
        self,
        params: Params,
        observation: th.Tensor,
        taken: th.Tensor,
        next_observation: th.Tensor,
        lengths: th.Tensor,
        order: th.Tensor,
        learning_rates: th.Tensor,
    ) -> None:
        """
        Before the epochs: reorder to the update's order, set the learning rates, run the health pass and recycle.

        :param params: The policies (update order, before any step)
        :param observation: Packed observations ``(N, W, 2)`` (update order)
        :param taken: Packed moves ``(N, W)``
        :param next_observation: Packed ``s'`` ``(N, W, 2)``
        :param lengths: Steps per agent ``(N,)``
        :param order: The update order (agent ``i`` of the update is agent ``order[i]`` of the state)
        :param learning_rates: The policies' step sizes ``(N,)`` float64 (update order)
        """
        state = self.state
        state.keep(order)
        self._restore = th.argsort(order)
        self.observation, self.taken, self.next_observation, self.lengths = observation, taken, next_observation, lengths
        n_minibatches = th.div(lengths + self.batch_size - 1, self.batch_size, rounding_mode="floor")
        rates = []
        for rate, count in zip(learning_rates.tolist(), n_minibatches.tolist()):
            factor = self.settings.step_budget / (rate * self.n_epochs * count * self.settings.n_disc_steps)
            rates.append(factor * rate)  # PPODICE: c * lr, c from disc_lr_factor="auto"
        state.optimizer.step_sizes = th.tensor(rates, dtype=th.float64)
        heldout, active, scores = self._health(params)
        recycled = self._recycle(scores)
        self.log = DiceLog(heldout, active, recycled, th.zeros_like(heldout), state.lam.clone())
        self.log.policy_kl = th.full_like(heldout, math.nan)
        self._sums = th.zeros(len(lengths), dtype=th.float64)
        self._counts = th.zeros(len(lengths), dtype=th.float64)

    def finish(self, params: Params) -> DiceLog:
        """After the epochs: the estimate over the iteration, the next lambda, and the state back in its order."""
        assert self.log is not None
        divergence = self._whole(params)
        if self.settings.dice_lambda == "target":
            lam = self.state.lam
            target = self.settings.target_divergence
            lam = th.where(divergence > 1.5 * target, lam * 2.0, th.where(divergence < target / 1.5, lam / 2.0, lam))
            self.state.lam = lam.clamp(*TARGET_LAMBDA_BOUNDS)
        self.log.divergence = divergence
        self.log.minibatch_divergence = self._sums / self._counts.clamp_min(1)
        restore = self._restore
        self.state.keep(restore)
        log = self.log
        for name in DiceLog.FIELDS:
            setattr(log, name, getattr(log, name)[restore])
        return log

    # ----- per minibatch ----------------------------------------------------------------------------------------
    def minibatch(
        self,
        leaf: Params,
        rows: slice,
        flat: th.Tensor,
        shape: tuple[int, int],
        mask: th.Tensor,
        count: th.Tensor,
        inputs: th.Tensor,
        logits: th.Tensor,
    ) -> th.Tensor | None:
        """
        K discriminator steps on the minibatch, then the policy's extra loss ``lambda * D`` per agent (its gradient
        only: the value is not ``D``), or None for a fixed ``lambda = 0``.

        :param leaf: The policies of the agents ``rows``, with gradients
        :param flat: The minibatch's flat indices into the packed ``(N, W)`` arrays
        :param inputs: What the policy read at the minibatch's ``s`` (the update's own)
        :param logits: The policy's logits there (with their graph)
        """
        policy, state, settings = self.policy, self.state, self.settings
        disc = {key: value[rows] for key, value in state.disc.items()}
        inputs_next = policy.inputs(take_steps(self.next_observation, flat, shape))
        probs = th.softmax(logits, dim=-1)
        probs_next = th.softmax(policy.head(leaf, inputs_next), dim=-1)
        one_hot = F.one_hot(take_steps(self.taken, flat, shape), N_MOVES).to(th.float32)
        rep0, rep_next = probs.detach(), probs_next.detach()
        for _ in range(settings.n_disc_steps):
            self._disc_step(disc, rows, inputs, inputs_next, rep0, one_hot, rep_next, mask, count)
        with th.no_grad():
            out, out_next = outputs_on_both(policy, disc, inputs, inputs_next)
            g0, g, g_next = (out * rep0).sum(-1), (out * one_hot).sum(-1), (out_next * rep_next).sum(-1)
            estimate, w = masked_estimate(g0, g, g_next, mask, count, settings.gamma)
        self._sums[rows] += estimate.to(th.float64)
        self._counts[rows] += 1
        if self.fixed_zero:
            return None
        # dD/drep: s0 rows (1 - gamma) / n * g(s0, .), s' rows gamma * w * g(s', .); zero on padding rows
        d_rep0 = th.where(mask[..., None], out * ((1.0 - settings.gamma) / count)[:, None, None], 0.0)
        d_rep_next = th.where(mask[..., None], out_next * (settings.gamma * w)[..., None], 0.0)
        surrogate = (d_rep0 * probs).sum(dim=(1, 2)) + (d_rep_next * probs_next).sum(dim=(1, 2))
        return state.lam[rows].to(th.float32) * surrogate

    def _disc_step(
        self,
        disc: Params,
        rows: slice,
        inputs: th.Tensor,
        inputs_next: th.Tensor,
        rep0: th.Tensor,
        one_hot: th.Tensor,
        rep_next: th.Tensor,
        mask: th.Tensor,
        count: th.Tensor,
    ) -> None:
        """One Adam step of the discriminators of the agents ``rows`` on ``-D + ortho penalty`` (in place)."""
        settings = self.settings
        leaf = {key: value.detach().requires_grad_(True) for key, value in disc.items()}
        out, out_next = outputs_on_both(self.policy, leaf, inputs, inputs_next)
        estimate, _ = masked_estimate(
            (out * rep0).sum(-1), (out * one_hot).sum(-1), (out_next * rep_next).sum(-1), mask, count, settings.gamma
        )
        (-estimate).sum().backward()
        grads = {key: tensor.grad for key, tensor in leaf.items() if tensor.grad is not None}
        if settings.ortho_coef > 0:  # PPODICE's analytic gradient of ortho * sum ||W W^T o (1 - I)||^2: 4 (W W^T o (1 - I)) W
            with th.no_grad():
                for index in range(len(leaf) // 2):
                    weight = disc[f"w{index}"]  # (N, in, out): torch's W transposed, so W W^T = weight^T weight
                    grad = grads[f"w{index}"]
                    if weight.shape[-1] > 1:
                        # elementwise products summed over one axis: a batched matmul's blocking depends on N
                        gram = (weight[:, :, :, None] * weight[:, :, None, :]).sum(dim=1)
                        gram.diagonal(dim1=1, dim2=2).zero_()
                        grad.add_((weight[:, :, :, None] * gram[:, None, :, :]).sum(dim=2), alpha=4.0 * settings.ortho_coef)
        self.state.optimizer.step_rows(self.state.disc, clip_grad_norms(grads, settings.max_grad_norm), rows)
        for key, value in self.state.disc.items():
            disc[key] = value[rows]

    # ----- whole-iteration passes -------------------------------------------------------------------------------
    def _outputs(self, params: Params, with_hidden: bool) -> tuple[th.Tensor, th.Tensor, th.Tensor, list[th.Tensor]]:
        """
        ``g(s, pi)``, ``g(s, a)``, ``g(s', pi)`` on every packed step ``(N, W)`` with the current policies and
        discriminators, and per hidden layer the pre-activation sign counts ``(N, width)`` (with_hidden).
        """
        policy, disc = self.policy, self.state.disc
        n_agents, width = self.taken.shape
        g0, g, g_next = th.zeros((n_agents, width)), th.zeros((n_agents, width)), th.zeros((n_agents, width))
        hidden = self.settings.layers(policy)
        counts = [th.zeros((n_agents, size)) for size in hidden]
        valid = th.arange(width)[None, :] < self.lengths[:, None]
        with th.no_grad():
            for start in range(0, width, PASS_BLOCK):
                part = slice(start, start + PASS_BLOCK)
                inputs = policy.inputs(self.observation[:, part])
                inputs_next = policy.inputs(self.next_observation[:, part])
                acts, acts_next = _forward(policy, disc, inputs), _forward(policy, disc, inputs_next)
                values = self._block_values(params, part, inputs, inputs_next, acts[-1], acts_next[-1], not with_hidden)
                g0[:, part], g[:, part], g_next[:, part] = values
                if with_hidden:  # PPODICE's health pass reads the hidden units on the (s0, s, s') rows (s0 = s)
                    keep = valid[:, part, None]
                    for layer in range(len(hidden)):
                        # a ReLU unit's slope is 1 where its output is positive (PPODICE: slope > ACTIVE_THRESHOLD)
                        on_s = th.where(keep, (acts[layer] > 0).to(th.float32), 0.0).sum(dim=1)
                        on_next = th.where(keep, (acts_next[layer] > 0).to(th.float32), 0.0).sum(dim=1)
                        counts[layer] += 2 * on_s + on_next
        return g0, g, g_next, counts

    def _block_values(
        self,
        params: Params,
        part: slice,
        inputs: th.Tensor,
        inputs_next: th.Tensor,
        out: th.Tensor,
        out_next: th.Tensor,
        after_update: bool,
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """
        One block of :meth:`_outputs`: ``g(s, pi)``, ``g(s, a)`` and ``g(s', pi)`` from the discriminator's outputs.

        :param after_update: False in the health pass before the update (``theta = theta_old``)
        """
        policy = self.policy
        probs = th.softmax(policy.head(params, inputs), dim=-1)
        probs_next = th.softmax(policy.head(params, inputs_next), dim=-1)
        one_hot = F.one_hot(self.taken[:, part], N_MOVES).to(th.float32)
        return (out * probs).sum(-1), (out * one_hot).sum(-1), (out_next * probs_next).sum(-1)

    def _health(self, params: Params) -> tuple[th.Tensor, th.Tensor, list[th.Tensor]]:
        """:return: The held-out estimate, the active fraction and each hidden layer's unit scores (ReDo's)"""
        g0, g, g_next, counts = self._outputs(params, with_hidden=True)
        estimate = _estimate_in_blocks(g0, g, g_next, self.lengths, self.settings.gamma)
        if not counts:
            return estimate.to(th.float64), th.full_like(estimate, math.nan, dtype=th.float64), []
        active = th.stack([(c > 0).sum(dim=1) for c in counts]).sum(dim=0) / sum(c.shape[1] for c in counts)
        rows = (3 * self.lengths).to(th.float32)[:, None]
        scores = []
        for c in counts:
            slope = c / rows  # ReLU: the fraction of rows on which the unit is active
            scores.append(slope / slope.mean(dim=1, keepdim=True).clamp_min(1e-12))
        return estimate.to(th.float64), active.to(th.float64), scores

    def _whole(self, params: Params) -> th.Tensor:
        g0, g, g_next, _ = self._outputs(params, with_hidden=False)
        return _estimate_in_blocks(g0, g, g_next, self.lengths, self.settings.gamma).to(th.float64)

    def _recycle(self, scores: list[th.Tensor]) -> th.Tensor:
        """ReDo on every agent with dormant units; :return: units recycled per agent"""
        recycled = th.zeros(len(self.lengths), dtype=th.float64)
        threshold = self.settings.recycle_threshold
        if threshold is None or not scores:
            return recycled
        disc, optimizer = self.state.disc, self.state.optimizer
        moments = [buffers for buffers in optimizer.state.values()]
        with th.no_grad():
            for layer, layer_scores in enumerate(scores):
                dormant_any = (layer_scores <= threshold).any(dim=1).nonzero().flatten().tolist()
                incoming, bias, outgoing = disc[f"w{layer}"], disc[f"b{layer}"], disc[f"w{layer + 1}"]
                for agent in dormant_any:
                    dormant = (layer_scores[agent] <= threshold).nonzero().flatten()
                    fresh = th.empty(incoming.shape[2], incoming.shape[1])  # torch's (out, in)
                    th.nn.init.orthogonal_(fresh, gain=math.sqrt(2), generator=self.state.generators[agent])
                    incoming[agent][:, dormant] = fresh[dormant].T
                    bias[agent][dormant] = 0.0
                    outgoing[agent][dormant, :] = 0.0
                    for buffers in moments:
                        buffers[f"w{layer}"][agent][:, dormant] = 0.0
                        buffers[f"b{layer}"][agent][dormant] = 0.0
                        buffers[f"w{layer + 1}"][agent][dormant, :] = 0.0
                    recycled[agent] += dormant.numel()
        return recycled
