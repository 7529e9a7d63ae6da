"""
``divergence_estimator="chain"``: the visitation divergence split by the chain rule of the KL divergence,

    KL(d_theta pi_theta || d_old pi_old) = KL(d_theta || d_old) + E_{s ~ d_theta} KL(pi_theta(.|s) || pi_old(.|s)),

the policy's own change in closed form (:mod:`sb3_ppodice.ppodice.policy_kl`) and the state shift from a
state-only discriminator ``g(s)``. The state part has the same change of variables as the joint estimate, with the
next state's term weighted by the probability ratio of the stored action, since
``E_{a ~ pi_theta(s)} E_{s' ~ P(s, a)}[g(s')] = E_{a ~ pi_old(s)}[w(s, a) E_{s'}[g(s')]]``,
``w = pi_theta(a|s) / pi_old(a|s)``:

    KL(d_theta || d_old) ~= max_g (1 - gamma) mean_i g(s0_i) - log mean_i exp(g(s_i) - gamma * w_i * g(s'_i))

(chi-square alike). Its gradient in ``theta`` runs through ``w``, the ratio PPO's loss already computes; the policy
part's runs through the closed-form KL. No action is drawn for either. The expectation over ``d_theta`` in the policy
part is taken over the rollout's states, the same approximation as PPO's own surrogate. ``docs/algorithm.md`` has
the derivation and what was measured.

A mixin of :class:`~sb3_ppodice.ppodice.ppodice.PPODICE`, which owns the attributes it reads.
"""

from collections.abc import Iterator

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.distributions import Distribution
from stable_baselines3.common.type_aliases import PyTorchObs
from stable_baselines3.common.utils import obs_as_tensor

from sb3_ppodice.ppodice.buffers import DiceDictRolloutBufferSamples, DiceRolloutBufferSamples
from sb3_ppodice.ppodice.disc_inputs import DiscInputs, cat_obs
from sb3_ppodice.ppodice.disc_trainer import DiscriminatorTrainer
from sb3_ppodice.ppodice.discriminator import DiscBatch
from sb3_ppodice.ppodice.policy_kl import distribution_params, policy_kl

#: The rollout is passed through the policy in chunks of at most this many rows (images: memory)
POLICY_PASS_CHUNK = 4096


class ChainRule(DiscInputs):
    """The chain-rule estimate of the visitation divergence and its policy term (a mixin of PPODICE)."""

    disc_trainer: DiscriminatorTrainer
    _last_policy_kl: float
    _last_state_divergence: float

    def _rollout_tensors(self) -> tuple[PyTorchObs, th.Tensor, th.Tensor]:
        """The flattened rollout's observations, actions (as PPO's ``evaluate_actions`` takes them) and old log-probs."""
        buf = self.rollout_buffer
        obs = obs_as_tensor(buf.observations, self.device)  # type: ignore[arg-type]
        actions = th.as_tensor(buf.actions, device=self.device)
        # as PPO's update hands them to evaluate_actions: Discrete as indices, the others as floats
        actions = actions.long().flatten() if isinstance(self.action_space, spaces.Discrete) else actions.float()
        old_log_prob = th.as_tensor(buf.log_probs, device=self.device).flatten()
        return obs, actions, old_log_prob

    def _policy_chunks(self, obs: PyTorchObs) -> Iterator[tuple[slice, Distribution]]:
        """
        The current policy's distribution on ``obs``, chunk by chunk. Use each before asking for the next: SB3's
        policies keep one distribution object and rebuild it in place at every pass.
        """
        n = int(next(iter(obs.values())).shape[0]) if isinstance(obs, dict) else int(obs.shape[0])
        for start in range(0, n, POLICY_PASS_CHUNK):
            rows = slice(start, min(start + POLICY_PASS_CHUNK, n))
            part = {k: v[rows] for k, v in obs.items()} if isinstance(obs, dict) else obs[rows]
            yield rows, self.policy.get_distribution(part)

    def _store_old_distribution(self) -> None:
        """Before the update's first step: the rollout policy's distribution parameters per row, into the buffer."""
        self.rollout_buffer.prepare()
        with th.no_grad():
            obs, _, _ = self._rollout_tensors()
            params = [distribution_params(dist) for _, dist in self._policy_chunks(obs)]
        self.rollout_buffer.old_distribution = th.cat(params).detach()

    def _state_batch(
        self, obs_0: PyTorchObs, obs: PyTorchObs, next_obs: PyTorchObs, next_weight: th.Tensor, update_stats: bool = False
    ) -> DiscBatch:
        """The state-only discriminator's batch: blocks s0, s, s' (no actions), the s' block weighted by ``next_weight``."""
        inputs = self._disc_inputs(obs, None, update_stats)
        inputs_0 = inputs if obs_0 is obs else self._disc_inputs(obs_0, None)
        inputs_next = self._disc_inputs(next_obs, None)
        n0 = int(next(iter(inputs_0.values())).shape[0]) if isinstance(inputs_0, dict) else int(inputs_0.shape[0])
        n = next_weight.shape[0]
        rep = th.zeros((n0 + 2 * n, 0), device=self.device)
        return DiscBatch(cat_obs([inputs_0, inputs, inputs_next]), rep, n0, n, next_weight.detach())

    def _chain_rollout_batch(self, next_weight: th.Tensor | None = None, update_stats: bool = False) -> DiscBatch:
        """
        The whole rollout as one state batch; ``next_weight`` defaults to 1 (``theta = theta_old``: the health check
        before the update, where the policies do not differ; the state part's estimand is then only the offset of
        using rollout states as the visitation distribution).
        """
        buf = self.rollout_buffer
        with th.no_grad():
            obs = obs_as_tensor(buf.observations, self.device)  # type: ignore[arg-type]
            next_obs = obs_as_tensor(buf.next_observations, self.device)  # type: ignore[arg-type]
            n = int(np.prod(buf.log_probs.shape))
            weight = th.ones(n, device=self.device) if next_weight is None else next_weight
            return self._state_batch(self._rollout_initial_states(obs), obs, next_obs, weight, update_stats)

    def _chain_rollout_divergence(self) -> float:
        """
        After the update, over the whole rollout: the state part at the current ratios plus the mean closed-form policy
        KL, the two parts kept for the logs (``train/divergence_state``, ``train/policy_kl``).
        """
        with th.no_grad():
            obs, actions, old_log_prob = self._rollout_tensors()
            old = self.rollout_buffer.old_distribution
            assert old is not None, "_store_old_distribution() must run before the update"
            log_probs, kls = [], []
            for rows, dist in self._policy_chunks(obs):
                log_probs.append(dist.log_prob(actions[rows]))
                kls.append(policy_kl(dist, old[rows]))
            weight = th.exp(th.cat(log_probs) - old_log_prob)
            state = float(self.disc_trainer.estimate(self._chain_rollout_batch(weight), need_rep_grad=False).estimate)
        self._last_state_divergence = state
        self._last_policy_kl = float(th.cat(kls).mean())
        return state + self._last_policy_kl

    def _chain_minibatch(
        self,
        rollout_data: DiceRolloutBufferSamples | DiceDictRolloutBufferSamples,
        ratio: th.Tensor,
        distribution: Distribution,
    ) -> tuple[DiscBatch, th.Tensor]:
        """
        One minibatch's pieces: the state batch (``ratio``, PPO's ``pi_theta(a|s) / pi_old(a|s)`` of the minibatch,
        detached in it) and the closed-form policy KL per row with its graph.
        """
        obs = rollout_data.observations
        batch = self._state_batch(self._initial_observations(obs, ratio.shape[0]), obs, rollout_data.next_observations, ratio)
        old = rollout_data.old_distribution
        assert old is not None, "_store_old_distribution() must run before the update"
        return batch, policy_kl(distribution, old)

    def _chain_surrogate(self, batch: DiscBatch, ratio: th.Tensor, kl: th.Tensor) -> tuple[float, th.Tensor]:
        """
        The minibatch's estimate (state part + mean policy KL) at the current ``psi``, and a scalar whose gradient in
        ``theta`` is that estimate's (through the ratios of the state part and the closed-form KL).
        """
        est = self.disc_trainer.estimate(batch, need_rep_grad=False)
        assert est.d_next_weight is not None
        kl_mean = kl.mean()
        surrogate = (est.d_next_weight.detach() * ratio).sum() + kl_mean
        return float(est.estimate) + float(kl_mean.detach()), surrogate
