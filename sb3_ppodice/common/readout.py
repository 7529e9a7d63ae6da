"""Reading an SB3 model's action distribution on a batch of states (for the diagnostics callbacks)."""

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.distributions import Distribution
from stable_baselines3.common.noise import ActionNoise, NormalActionNoise, VectorizedActionNoise
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.type_aliases import PyTorchObs

from sb3_ppodice.common.distributions import (
    BernoulliParams,
    CategoricalParams,
    DistributionParams,
    GaussianParams,
    MultiCategoricalParams,
    bernoulli_entropy,
    categorical_entropy,
    discretized_gaussian_entropy,
    params_from_sb3_distribution,
)

__all__ = [
    "PolicyOutput",
    "box_bounds",
    "discretized_entropy",
    "eval_mode",
    "normal_noise",
    "policy_output",
    "select_states",
    "to_float64",
    "with_params",
]


# ------------------------------------------------------------------------------------------------
# Reading an SB3 model's action distribution
# ------------------------------------------------------------------------------------------------
@dataclass
class PolicyOutput:
    """The action distribution of a model on a batch of states."""

    params: DistributionParams
    # Bounds for the discretised entropy (Box), in the space where ``params`` lives; None: not bounded.
    low: np.ndarray | None
    high: np.ndarray | None
    # False for a deterministic actor plus exploration noise (TD3): no KL, entropy or log std then.
    stochastic: bool
    # Half-widths of the env's Box when the action is squashed to [-1, 1] (entropy in env units)
    squash_half_range: np.ndarray | None = None
    sb3_distribution: Distribution | None = None


def normal_noise(action_noise: ActionNoise | None) -> tuple[np.ndarray, np.ndarray] | None:
    """(mean, std) of a Gaussian exploration noise, or None when there is none or it is not Gaussian."""
    noise = action_noise.base_noise if isinstance(action_noise, VectorizedActionNoise) else action_noise
    if isinstance(noise, NormalActionNoise):
        return np.asarray(noise._mu, dtype=np.float64), np.asarray(noise._sigma, dtype=np.float64)
    return None


def box_bounds(space: spaces.Space) -> tuple[np.ndarray | None, np.ndarray | None]:
    if isinstance(space, spaces.Box):
        low, high = space.low.astype(np.float64).reshape(-1), space.high.astype(np.float64).reshape(-1)
        if np.isfinite(low).all() and np.isfinite(high).all():
            return low, high
    return None, None


def policy_output(model: Any, obs: PyTorchObs) -> PolicyOutput | None:
    """
    The model's action distribution on ``obs`` (call under ``th.no_grad()``), or None when there is
    none this module understands (e.g. DQN, or TD3 with a non-Gaussian noise).
    """
    policy = model.policy
    space = model.action_space
    low, high = box_bounds(space)
    if isinstance(policy, ActorCriticPolicy):  # PPO, PPODICE, A2C
        dist = policy.get_distribution(obs)
        params = params_from_sb3_distribution(dist)
        output = PolicyOutput(params, low, high, stochastic=True, sb3_distribution=dist)
    else:
        actor = getattr(policy, "actor", None)
        if actor is None or not isinstance(space, spaces.Box):
            return None
        if hasattr(actor, "get_action_dist_params"):  # SAC: tanh-squashed Gaussian
            mean, log_std, kwargs = actor.get_action_dist_params(obs)
            dist = actor.action_dist.proba_distribution(mean, log_std, **kwargs)
            output = PolicyOutput(params_from_sb3_distribution(dist), low, high, stochastic=True, sb3_distribution=dist)
        else:
            # TD3 / DDPG: the action is clip(actor(s) + noise, -1, 1) in the scaled space (see
            # OffPolicyAlgorithm._sample_action): a clipped Gaussian there, a point mass without noise.
            noise = normal_noise(model.action_noise)
            if noise is None and model.action_noise is not None:
                return None
            mean = actor(obs).to(th.float64)
            noise_mean, noise_std = noise if noise is not None else (np.zeros(1), np.zeros(1))
            params = GaussianParams(
                mean=mean + th.as_tensor(noise_mean, dtype=th.float64, device=mean.device),
                std=th.as_tensor(noise_std, dtype=th.float64, device=mean.device).expand_as(mean),
            )
            ones = np.ones(mean.shape[1])
            return PolicyOutput(params, -ones, ones, stochastic=False)
    if isinstance(output.params, GaussianParams) and output.params.squashed and low is not None and high is not None:
        # SB3 squashes to [-1, 1] and maps linearly to [low, high]: equal bins in one are equal in the other.
        output.squash_half_range = (high - low) / 2.0
        output.low, output.high = -np.ones_like(low), np.ones_like(high)
    return output


def select_states(params: DistributionParams, index: th.Tensor | None) -> DistributionParams:
    """Rows ``index`` of a distribution (all rows when None)."""
    if index is None:
        return params
    if isinstance(params, GaussianParams):
        return GaussianParams(params.mean[index], params.std[index], params.squashed)
    if isinstance(params, CategoricalParams):
        return CategoricalParams(params.logits[index])
    if isinstance(params, MultiCategoricalParams):
        return MultiCategoricalParams(tuple(lg[index] for lg in params.logits))
    return BernoulliParams(params.logits[index])


def discretized_entropy(output: PolicyOutput, n_bins: int) -> tuple[float, float] | None:
    """(entropy in nats, normalised to [0, 1]), averaged over dimensions and states; None if undefined."""
    params = output.params
    if isinstance(params, GaussianParams):
        if output.low is None or output.high is None:
            return None
        per_state_dim = discretized_gaussian_entropy(params.mean, params.std, output.low, output.high, n_bins, params.squashed)
        value = per_state_dim.mean().item()
        return value, value / math.log(n_bins)
    if isinstance(params, CategoricalParams):
        n_actions = params.logits.shape[-1]
        value = categorical_entropy(params.logits.double()).mean().item()
        return value, (value / math.log(n_actions) if n_actions > 1 else float("nan"))
    if isinstance(params, MultiCategoricalParams):
        per_dim = [categorical_entropy(lg.double()).mean().item() for lg in params.logits]
        sizes = [lg.shape[-1] for lg in params.logits]
        normalized = [h / math.log(k) for h, k in zip(per_dim, sizes, strict=True) if k > 1]
        return float(np.mean(per_dim)), (float(np.mean(normalized)) if normalized else float("nan"))
    value = bernoulli_entropy(params.logits.double()).mean().item()
    return value, value / math.log(2.0)


def to_float64(params: DistributionParams) -> DistributionParams:
    if isinstance(params, GaussianParams):
        return GaussianParams(params.mean.double(), params.std.double(), params.squashed)
    if isinstance(params, CategoricalParams):
        return CategoricalParams(params.logits.double())
    if isinstance(params, MultiCategoricalParams):
        return MultiCategoricalParams(tuple(lg.double() for lg in params.logits))
    return BernoulliParams(params.logits.double())


# ------------------------------------------------------------------------------------------------
# PolicyDiagnosticsCallback
# ------------------------------------------------------------------------------------------------


def with_params(output: PolicyOutput, params: DistributionParams) -> PolicyOutput:
    return PolicyOutput(params, output.low, output.high, output.stochastic, output.squash_half_range)


class eval_mode:
    """Evaluate the policy in eval mode (batch norm, dropout) and restore its mode afterwards."""

    def __init__(self, model: Any) -> None:
        self.policy = model.policy

    def __enter__(self) -> None:
        self.was_training = self.policy.training
        self.policy.set_training_mode(False)

    def __exit__(self, *args: object) -> None:
        self.policy.set_training_mode(self.was_training)
