"""
What the discriminator reads, and the policy passes that give it: the discriminator's input space, the inputs of
the blocks ``s0``, ``s`` and ``s'`` (the observations, or the policy's standardised actor features), the draws of
``a0`` and ``a'`` from the passes PPO's update already makes, and the whole rollout as one discriminator batch.

A mixin of :class:`~sb3_ppodice.ppodice.ppodice.PPODICE`, which owns the attributes it reads.
"""

from typing import TYPE_CHECKING, NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.distributions import Distribution
from stable_baselines3.common.policies import ActorCriticPolicy, BaseModel
from stable_baselines3.common.running_mean_std import RunningMeanStd
from stable_baselines3.common.type_aliases import PyTorchObs
from stable_baselines3.common.utils import obs_as_tensor

from sb3_ppodice.ppodice.buffers import DiceDictRolloutBuffer, DiceRolloutBuffer
from sb3_ppodice.ppodice.discriminator import DiscBatch, action_representation
from sb3_ppodice.ppodice.regularizer import PolicySample, sample_representation

if TYPE_CHECKING:
    from stable_baselines3 import PPO as _Algorithm
else:
    _Algorithm = object

#: disc_input="policy_features": the standardised features' variance floor and clip (as VecNormalize's)
DISC_FEATURE_EPS = 1e-8
DISC_FEATURE_CLIP = 10.0
#: ... and the number of rollouts that the running statistics' older part weighs at most
DISC_FEATURE_WINDOW = 100


class PolicyPass(NamedTuple):
    """What the update's forward pass on a minibatch gives: PPO's three terms, and the regulariser's pieces."""

    values: th.Tensor
    log_prob: th.Tensor
    entropy: th.Tensor | None
    sample_0: PolicySample | None  # a0 ~ pi_theta(.|s) from the same pass (joint estimate, initial_states="rollout")
    distribution: Distribution | None  # the pass's action distribution (None when the policy has its own evaluate_actions)


def cat_obs(blocks: list[PyTorchObs]) -> PyTorchObs:
    """The blocks stacked along the batch axis (tensors, or dicts of tensors key by key)."""
    if isinstance(blocks[0], dict):
        return {key: th.cat([b[key] for b in blocks], dim=0) for key in blocks[0]}  # type: ignore[index]
    return th.cat(blocks, dim=0)  # type: ignore[arg-type]


class DiscInputs(_Algorithm):
    """The discriminator's inputs and the policy passes that draw ``a0`` and ``a'`` (a mixin of PPODICE)."""

    disc_input: str
    disc_action_scale: str
    divergence_estimator: str
    _disc_action_std: th.Tensor | None
    disc_feature_rms: RunningMeanStd | None
    initial_states: str
    rollout_buffer: DiceRolloutBuffer | DiceDictRolloutBuffer  # type: ignore[assignment]
    _dice_generator: th.Generator
    _dice_np_rng: np.random.Generator

    def _disc_observation_space(self) -> spaces.Space:
        """What the discriminator reads: the observations, or the policy's (actor) features as a flat Box."""
        if self.disc_input == "observation":
            return self.observation_space
        features_dim = int(self.policy.pi_features_extractor.features_dim)
        return spaces.Box(-np.inf, np.inf, (features_dim,), np.float32)

    def _set_disc_action_scale(self) -> None:
        """
        ``disc_action_scale="policy_std"``: this update's divisor of the Box actions the discriminator reads, the
        rollout policy's standard deviation per action dimension, averaged over the rollout's states (one forward
        pass, no noise drawn). Set before the update's first discriminator batch and fixed until the next update.
        """
        if self.disc_action_scale != "policy_std" or not isinstance(self.action_space, spaces.Box):
            self._disc_action_std = None
            return
        self.rollout_buffer.prepare()  # flattened, as the health check's batch reads it
        with th.no_grad():
            obs = obs_as_tensor(self.rollout_buffer.observations, self.device)  # type: ignore[arg-type]
            normal = self.policy.get_distribution(obs).distribution
            assert isinstance(normal, th.distributions.Normal), "disc_action_scale='policy_std' needs a Gaussian policy"
            std = normal.scale.reshape(normal.scale.shape[0], -1).mean(dim=0)
        self._disc_action_std = std.clamp_min(1e-6)

    def _scaled_rep(self, rep: th.Tensor) -> th.Tensor:
        """Box actions as the discriminator reads them (divided by :attr:`_disc_action_std` when it is set)."""
        return rep if self._disc_action_std is None else rep / self._disc_action_std

    def _scaled_sample(self, sample: PolicySample) -> PolicySample:
        """A Box sample with its ``rep`` scaled as :meth:`_scaled_rep` does (the graph to theta kept)."""
        return sample if self._disc_action_std is None else sample._replace(rep=self._scaled_rep(sample.rep))

    def _disc_obs(self, obs: PyTorchObs) -> PyTorchObs:
        """
        The discriminator's input for ``obs``: the observations themselves, or the policy's actor features of them,
        detached (``disc_input="policy_features"``: the discriminator is then an MLP on those features and its steps
        no longer pass through a trunk of its own).
        """
        if self.disc_input == "observation":
            return obs
        with th.no_grad():
            return BaseModel.extract_features(self.policy, obs, self.policy.pi_features_extractor)

    def _disc_inputs(self, obs: PyTorchObs, known: PyTorchObs | None, update_stats: bool = False) -> PyTorchObs:
        """
        The discriminator's input for ``obs`` (``known``: what a forward pass of the policy already gave for it).

        The policy's features are standardised by :attr:`disc_feature_rms`, running statistics of the rollouts'
        features, updated first when ``update_stats`` (once per update, by the health check: fixed within an update;
        the older rollouts weigh as ``DISC_FEATURE_WINDOW`` rollouts at most) and clipped to +-10. A CNN's features
        are non-negative after its last ReLU and much alike from frame to frame, so a unit on the raw features is on
        for every state of a rollout or for none; on the standardised ones its pre-activation changes sign across
        states.
        """
        inputs = self._disc_obs(obs) if known is None else known
        rms = self.disc_feature_rms
        if rms is None:
            return inputs
        assert isinstance(inputs, th.Tensor)
        if update_stats:  # a window of about the last DISC_FEATURE_WINDOW rollouts: the features move as the policy learns
            rms.count = min(rms.count, DISC_FEATURE_WINDOW * inputs.shape[0])
            rms.update(inputs.detach().cpu().double().numpy())
        mean = th.as_tensor(rms.mean, dtype=inputs.dtype, device=inputs.device)
        std = th.as_tensor(np.sqrt(rms.var + DISC_FEATURE_EPS), dtype=inputs.dtype, device=inputs.device)
        return th.clamp((inputs - mean) / std, -DISC_FEATURE_CLIP, DISC_FEATURE_CLIP)

    def _disc_blocks(
        self,
        obs_0: PyTorchObs,
        obs: PyTorchObs,
        next_obs: PyTorchObs,
        sample_0: PolicySample,
        sample_next: PolicySample,
        update_stats: bool = False,
    ) -> tuple[PyTorchObs, PyTorchObs, PyTorchObs]:
        """
        The discriminator's inputs for the blocks s0, s and s', from the policy passes that drew ``a0`` and ``a'``
        where they give them (those of ``s`` serve ``s0`` when the initial states are the rollout states).
        """
        inputs = self._disc_inputs(obs, sample_0.features if obs_0 is obs else None, update_stats)
        inputs_0 = inputs if obs_0 is obs else self._disc_inputs(obs_0, sample_0.features)
        return inputs_0, inputs, self._disc_inputs(next_obs, sample_next.features)

    def _evaluate_with_distribution(self, obs: PyTorchObs, actions: th.Tensor) -> PolicyPass:
        """
        ``policy.evaluate_actions`` plus its distribution and, for the joint estimate, a sample from it, so that in
        ``initial_states="rollout"`` mode ``a0`` costs no extra forward pass (and the chain rule's closed-form KL
        none either). Only for policies that keep SB3's ``evaluate_actions``; the same operations in the same order,
        so the PPO terms are unchanged.
        """
        policy = self.policy
        chain = self.divergence_estimator == "chain"
        if type(policy).evaluate_actions is not ActorCriticPolicy.evaluate_actions or (
            self.initial_states != "rollout" and not chain
        ):
            values, log_prob, entropy = policy.evaluate_actions(obs, actions)
            return PolicyPass(values, log_prob, entropy, None, None)
        features = policy.extract_features(obs)
        if policy.share_features_extractor:
            latent_pi, latent_vf = policy.mlp_extractor(features)
        else:
            pi_features, vf_features = features
            latent_pi = policy.mlp_extractor.forward_actor(pi_features)
            latent_vf = policy.mlp_extractor.forward_critic(vf_features)
        distribution = policy._get_action_dist_from_latent(latent_pi)
        log_prob = distribution.log_prob(actions)
        values = policy.value_net(latent_vf)
        entropy = distribution.entropy()
        if chain:  # the state-only discriminator reads no actions: nothing to draw
            return PolicyPass(values, log_prob, entropy, None, distribution)
        sample = self._scaled_sample(sample_representation(distribution, self._dice_generator))
        if self.disc_input == "policy_features":  # the discriminator reads these features, detached: no second pass
            actor_features: th.Tensor = features if policy.share_features_extractor else pi_features  # type: ignore[assignment]
            sample = sample._replace(features=actor_features.detach())
        return PolicyPass(values, log_prob, entropy, sample, distribution)

    def _sample(self, obs: PyTorchObs, generator: th.Generator | None = None) -> PolicySample:
        """
        A draw from ``pi_theta(.|obs)``; with ``disc_input="policy_features"`` the same forward pass also gives the
        discriminator's input for ``obs`` (the actor features, detached: the numbers :meth:`_disc_obs` computes),
        for policies that keep SB3's ``get_distribution``.
        """
        generator = self._dice_generator if generator is None else generator
        policy = self.policy
        if self.disc_input != "policy_features" or type(policy).get_distribution is not ActorCriticPolicy.get_distribution:
            return self._scaled_sample(sample_representation(policy.get_distribution(obs), generator))
        features = BaseModel.extract_features(policy, obs, policy.pi_features_extractor)
        distribution = policy._get_action_dist_from_latent(policy.mlp_extractor.forward_actor(features))
        return self._scaled_sample(sample_representation(distribution, generator))._replace(features=features.detach())

    def _initial_observations(self, rollout_obs: PyTorchObs, n: int) -> PyTorchObs:
        if self.initial_states == "rollout" or self.rollout_buffer.n_initial_states == 0:
            return rollout_obs
        return self.rollout_buffer.sample_initial_states(self._dice_np_rng, n)

    def _rollout_initial_states(self, obs: PyTorchObs) -> PyTorchObs:
        """The whole rollout's initial states: every episode start kept (``"episode_starts"``), else the rollout's ``obs``."""
        buf = self.rollout_buffer
        return buf.all_initial_states() if self.initial_states == "episode_starts" and buf.n_initial_states > 0 else obs

    def _rollout_batch(self, generator: th.Generator | None = None, update_stats: bool = False) -> DiscBatch:
        """
        The whole rollout as one discriminator batch, with ``a0`` and ``a'`` drawn from the current policy.

        :param generator: The noise for the draws (default: the regulariser's stream)
        :param update_stats: Update the policy features' running statistics with the rollout's states first
        """
        buf = self.rollout_buffer
        with th.no_grad():
            obs = obs_as_tensor(buf.observations, self.device)  # type: ignore[arg-type]
            next_obs = obs_as_tensor(buf.next_observations, self.device)  # type: ignore[arg-type]
            rep = self._scaled_rep(action_representation(self.action_space, th.as_tensor(buf.actions, device=self.device)))
            obs0 = self._rollout_initial_states(obs)
            sample_0 = self._sample(obs0, generator)
            sample_next = self._sample(next_obs, generator)
            blocks = cat_obs(list(self._disc_blocks(obs0, obs, next_obs, sample_0, sample_next, update_stats)))
            n0 = sample_0.rep.shape[0]
            return DiscBatch(blocks, th.cat([sample_0.rep, rep, sample_next.rep]), n0, rep.shape[0])
