"""
PPODICE's ``divergence_estimator="chain"`` on the batched engine: the visitation divergence split by the chain rule
of the KL divergence, as :mod:`sb3_ppodice.ppodice.chain` computes it for one agent,

    ``KL(d_theta pi_theta || d_old pi_old) = KL(d_theta || d_old) + E_{s ~ d_theta} KL(pi_theta(.|s) || pi_old(.|s))``.

* **The policy part in closed form**: before the update's first step the policies' log-probabilities over the 9
  moves are stored on every packed step (the rollout policy, ``theta_old``); each minibatch takes the exact KL of
  the current softmax from them on its rows, with its gradient, and averages it over the rows.
* **The state shift from a state-only discriminator** ``g(s)`` (one output, read from what the policy reads), with
  the next state's term weighted by the stored move's probability ratio ``w = pi_theta(a|s) / pi_old(a|s)``:

      ``D_state = (1 - gamma) mean g(s) - log mean exp(g(s) - gamma * w * g(s'))``,

  ``s`` serving as ``s0`` (PPODICE's ``initial_states="rollout"``). The discriminator's ``K`` steps see ``w``
  detached; the policy's term is ``lambda * (sum_i dD/dw_i * w_i + mean KL)``, whose gradient in ``theta`` is the
  estimate's, through the ratios and the closed-form KL, with ``dD/dw_i = gamma * softmax_i(r) * g(s'_i)``.

The health pass runs before the update, where ``theta = theta_old``: the ratios are 1 and the policy part is 0, so
the held-out estimate is the state part alone, as in PPODICE. The estimate after the update (which the target mode
follows) is the state part at the updated policy's ratios plus the mean policy KL over the iteration's steps;
:attr:`~.dice_settings.DiceLog.policy_kl` keeps the second. ``docs/algorithm.md`` ("The chain rule") has the
derivation; ``tests/stepsize/test_ppodice.py`` checks one update against ``PPODICE(divergence_estimator="chain")``.
"""

import torch as th

from sb3_ppodice.stepsize.batched.dice import PASS_BLOCK, DiceRegularizer, DiceState, masked_estimate, outputs_on_both
from sb3_ppodice.stepsize.batched.dice_settings import N_MOVES, DiceSettings
from sb3_ppodice.stepsize.batched.policies import Params, Policy
from sb3_ppodice.stepsize.batched.rollout import take_steps

__all__ = ["ChainRegularizer", "regularizer_for"]


def _log_softmax(logits: th.Tensor) -> th.Tensor:
    """``log_softmax`` over the last axis, computed as :func:`~.policies.log_softmax_at` does"""
    top = logits.amax(dim=-1, keepdim=True).detach()
    return logits - ((logits - top).exp().sum(dim=-1, keepdim=True).log() + top)


def _at(values: th.Tensor, index: th.Tensor) -> th.Tensor:
    """``values[..., index]`` over the last axis, one index per row"""
    return values.gather(-1, index.unsqueeze(-1)).squeeze(-1)


def _policy_kl(log_probs: th.Tensor, old_log_probs: th.Tensor) -> th.Tensor:
    """``KL(pi_theta || pi_old)`` per step over the last axis: ``sum_a pi_theta(a) (log pi_theta(a) - log pi_old(a))``"""
    return (log_probs.exp() * (log_probs - old_log_probs)).sum(dim=-1)


class ChainRegularizer(DiceRegularizer):
    """:class:`~.dice.DiceRegularizer` with the chain-rule estimate (see the module's docstring)."""

    def __init__(self, policy: Policy, state: DiceState, settings: DiceSettings, n_epochs: int, batch_size: int) -> None:
        if settings.divergence_estimator != "chain":
            raise ValueError(f"ChainRegularizer needs divergence_estimator='chain', got {settings.divergence_estimator!r}")
        super().__init__(policy, state, settings, n_epochs, batch_size)
        self._old_log_probs = th.zeros(0)
        self._kl_sums = th.zeros(0, dtype=th.float64)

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
        """The rollout policies' log-probabilities over the moves on every packed step, then :meth:`DiceRegularizer.start`"""
        policy = self.policy
        n_agents, width = taken.shape
        with th.no_grad():
            blocks = [
                _log_softmax(policy.head(params, policy.inputs(observation[:, start : start + PASS_BLOCK])))
                for start in range(0, width, PASS_BLOCK)
            ]
        self._old_log_probs = th.cat(blocks, dim=1) if blocks else th.zeros((n_agents, 0, N_MOVES))
        super().start(params, observation, taken, next_observation, lengths, order, learning_rates)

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
        """K steps of the state-only discriminators, then ``lambda`` times the chain rule's term (see the module)."""
        policy, state, settings = self.policy, self.state, self.settings
        disc = {key: value[rows] for key, value in state.disc.items()}
        inputs_next = policy.inputs(take_steps(self.next_observation, flat, shape))
        taken = take_steps(self.taken, flat, shape)
        old_log_probs = take_steps(self._old_log_probs, flat, shape)  # flat indexes the packed arrays from agent 0
        log_probs = _log_softmax(logits)  # one pass for the ratio and the KL (the ratio is PPO's, bit for bit)
        ratio = th.exp(_at(log_probs, taken) - _at(old_log_probs, taken))
        kl_mean = th.where(mask, _policy_kl(log_probs, old_log_probs), 0.0).sum(dim=1) / count
        ones = th.ones((*shape, 1))
        weight = ratio.detach()[..., None]
        for _ in range(settings.n_disc_steps):
            self._disc_step(disc, rows, inputs, inputs_next, ones, ones, weight, mask, count)
        with th.no_grad():
            out, out_next = outputs_on_both(policy, disc, inputs, inputs_next)
            g, g_next = out[..., 0], out_next[..., 0]
            estimate, softmax = masked_estimate(g, g, weight[..., 0] * g_next, mask, count, settings.gamma)
        self._sums[rows] += (estimate + kl_mean.detach()).to(th.float64)
        self._counts[rows] += 1
        if self.fixed_zero:
            return None
        d_weight = th.where(mask, settings.gamma * softmax * g_next, 0.0)
        surrogate = th.where(mask, d_weight * ratio, 0.0).sum(dim=1) + kl_mean
        return state.lam[rows].to(th.float32) * surrogate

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
        ``g(s)``, ``g(s)`` and ``w * g(s')``: the ratio at the current policy after the update, 1 before it. After
        the update the same pass adds the block's policy KL to :attr:`_kl_sums`, for :meth:`_whole`.
        """
        g, g_next = out[..., 0], out_next[..., 0]
        if not after_update:
            return g, g, g_next
        taken, old = self.taken[:, part], self._old_log_probs[:, part]
        log_probs = _log_softmax(self.policy.head(params, inputs))
        valid = (part.start + th.arange(taken.shape[1]))[None, :] < self.lengths[:, None]
        self._kl_sums += th.where(valid, _policy_kl(log_probs, old), 0.0).sum(dim=1).to(th.float64)
        ratio = th.exp(_at(log_probs, taken) - _at(old, taken))
        return g, g, ratio * g_next

    def _whole(self, params: Params) -> th.Tensor:
        """The state part at the updated policies' ratios plus the mean closed-form policy KL over each agent's steps"""
        self._kl_sums = th.zeros(len(self.lengths), dtype=th.float64)
        state_part = super()._whole(params)  # its pass fills _kl_sums (_block_values)
        policy_kl = self._kl_sums / self.lengths.to(th.float64)
        assert self.log is not None
        self.log.policy_kl = policy_kl
        return state_part + policy_kl


def regularizer_for(
    policy: Policy, state: DiceState, settings: DiceSettings, n_epochs: int, batch_size: int
) -> DiceRegularizer:
    """The regulariser of ``settings.divergence_estimator``: :class:`~.dice.DiceRegularizer` or :class:`ChainRegularizer`"""
    cls = ChainRegularizer if settings.divergence_estimator == "chain" else DiceRegularizer
    return cls(policy, state, settings, n_epochs, batch_size)
