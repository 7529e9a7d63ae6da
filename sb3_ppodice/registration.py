"""
The package's gymnasium ids, registered when ``sb3_ppodice`` is imported. The entry points are strings, so nothing of
the step-size study (:mod:`sb3_ppodice.stepsize`) is imported until one of its envs is made: the algorithm stays
free of the study.
"""

import gymnasium as gym

__all__ = ["TWO_GOAL_DISCRETE_ID", "TWO_GOAL_ID", "TWO_GOAL_MAX_STEPS", "register_envs"]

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
