"""sb3-ppodice: PPO-DICE (Touati et al., UAI 2020) for Stable-Baselines3."""

import os

from sb3_ppodice import moved
from sb3_ppodice.common.callbacks import (
    EntropyCollapseCallback,
    PolicyDiagnosticsCallback,
    StopTrainingOnMaxIterations,
    StopTrainingOnRewardLowerBound,
)
from sb3_ppodice.ppodice import PPODICE, DiceDictRolloutBuffer, DiceRolloutBuffer
from sb3_ppodice.registration import register_envs

moved.install()  # the old module names (before the split into three products) still import
register_envs()  # sb3_ppodice/TwoGoal-v0 and TwoGoalDiscrete-v0, the step-size study's worlds

with open(os.path.join(os.path.dirname(__file__), "version.txt")) as _file_handler:
    __version__ = _file_handler.read().strip()

__all__ = [
    "PPODICE",
    "DiceDictRolloutBuffer",
    "DiceRolloutBuffer",
    "EntropyCollapseCallback",
    "PolicyDiagnosticsCallback",
    "StopTrainingOnMaxIterations",
    "StopTrainingOnRewardLowerBound",
    "__version__",
]
