"""Environments and wrappers of the step-size study; importing this module registers the TwoGoal envs."""

import gymnasium as gym

from sb3_ppodice.stepsize.envs.tile_coding import TileCodingWrapper
from sb3_ppodice.stepsize.envs.two_goal import TwoGoalDiscreteEnv, TwoGoalEnv

TWO_GOAL_ID = "sb3_ppodice/TwoGoal-v0"
TWO_GOAL_DISCRETE_ID = "sb3_ppodice/TwoGoalDiscrete-v0"
TWO_GOAL_MAX_STEPS = 200


def register_envs() -> None:
    """Register the TwoGoal envs with gymnasium (idempotent)."""
    for env_id, entry_point in (
        (TWO_GOAL_ID, "sb3_ppodice.stepsize.envs.two_goal:TwoGoalEnv"),
        (TWO_GOAL_DISCRETE_ID, "sb3_ppodice.stepsize.envs.two_goal:TwoGoalDiscreteEnv"),
    ):
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=entry_point, max_episode_steps=TWO_GOAL_MAX_STEPS, reward_threshold=9.0)


register_envs()

__all__ = [
    "TWO_GOAL_DISCRETE_ID",
    "TWO_GOAL_ID",
    "TileCodingWrapper",
    "TwoGoalDiscreteEnv",
    "TwoGoalEnv",
    "register_envs",
]
