"""Environments and wrappers of the step-size study (their ids are registered by :mod:`sb3_ppodice.registration`)."""

from sb3_ppodice.registration import TWO_GOAL_DISCRETE_ID, TWO_GOAL_ID, TWO_GOAL_MAX_STEPS, register_envs
from sb3_ppodice.stepsize.envs.tile_coding import TileCodingWrapper
from sb3_ppodice.stepsize.envs.two_goal import TwoGoalDiscreteEnv, TwoGoalEnv

__all__ = [
    "TWO_GOAL_DISCRETE_ID",
    "TWO_GOAL_ID",
    "TWO_GOAL_MAX_STEPS",
    "TileCodingWrapper",
    "TwoGoalDiscreteEnv",
    "TwoGoalEnv",
    "register_envs",
]
