"""Diagnostics shared by all algorithms: pure distribution maths and SB3 callbacks."""

from sb3_ppodice.common.callbacks import (
    EntropyCollapseCallback,
    EntropyCollapseDetector,
    EntropyCollapseWarning,
    PolicyDiagnosticsCallback,
    StopTrainingOnMaxIterations,
    StopTrainingOnRewardLowerBound,
    UpdateDiagnostics,
    reward_lower_bound,
)

__all__ = [
    "EntropyCollapseCallback",
    "EntropyCollapseDetector",
    "EntropyCollapseWarning",
    "PolicyDiagnosticsCallback",
    "StopTrainingOnMaxIterations",
    "StopTrainingOnRewardLowerBound",
    "UpdateDiagnostics",
    "reward_lower_bound",
]
