"""Policies shared by PPO, PPODICE and REINFORCE."""

from typing import Any

from gymnasium import spaces
from stable_baselines3.common.distributions import SquashedDiagGaussianDistribution
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.preprocessing import get_action_dim
from stable_baselines3.common.type_aliases import Schedule


class SquashedGaussianActorCriticPolicy(ActorCriticPolicy):
    """
    Actor-critic policy whose actions are ``tanh`` of a state-independent-std diagonal Gaussian, rescaled to the
    action bounds, without gSDE.

    SB3's ``ActorCriticPolicy`` squashes only with gSDE (``squash_output=True`` asserts ``use_sde``). Squashing
    keeps every sampled action inside the bounds, so the step-size study can compare it with a clipped Gaussian.
    ``entropy()`` has no closed form for the squashed distribution: PPO then uses ``-log_prob`` as its estimate.
    Accepts every ``ActorCriticPolicy`` argument (``use_sde`` must stay False).
    """

    def __init__(self, observation_space: spaces.Space, action_space: spaces.Space, lr_schedule: Schedule, **kwargs: Any):
        if not isinstance(action_space, spaces.Box):
            raise ValueError(f"SquashedGaussianActorCriticPolicy needs a Box action space, got {action_space}")
        if kwargs.get("use_sde", False):
            raise ValueError("SquashedGaussianActorCriticPolicy does not use gSDE: pass use_sde=False")
        kwargs.pop("squash_output", None)
        super().__init__(observation_space, action_space, lr_schedule, **kwargs)

    def _build(self, lr_schedule: Schedule) -> None:
        self.action_dist = SquashedDiagGaussianDistribution(get_action_dim(self.action_space))
        self._squash_output = True
        super()._build(lr_schedule)


__all__ = ["SquashedGaussianActorCriticPolicy"]
