"""
Diagnostics callbacks: what a policy update did to the action distribution, entropy-collapse
detection, and the reward lower-bound stopping rule of the step-size study.

- :class:`PolicyDiagnosticsCallback`: exact KL(old || new) over the rollout, clip fraction after the
  whole update, entropy, discretised action entropy and mean log std, for every (or every
  ``update_freq``-th) policy update; PPO, PPODICE, A2C, and SAC / TD3 where each quantity applies.
- :class:`EntropyCollapseCallback`: child of :class:`PolicyDiagnosticsCallback`; warns (and can stop
  training) when the discretised entropy stays below a fraction of its initial value.
- :class:`StopTrainingOnRewardLowerBound`: stops when ``mean(G) - 3 std(G) / sqrt(n) >= threshold`` over
  the last ``n`` episode returns; :class:`StopTrainingOnMaxIterations`: stops after ``n`` rollouts.

Each can also append its rows to a CSV file (``csv_path``; ``"auto"``: a file in the logger's folder),
so that a harness can read them without TensorBoard. The maths lives in :mod:`sb3_ppodice.common.distributions`.
"""

from sb3_ppodice.common.callbacks.collapse import EntropyCollapseCallback, EntropyCollapseDetector, EntropyCollapseWarning
from sb3_ppodice.common.callbacks.diagnostics import PolicyDiagnosticsCallback, UpdateDiagnostics
from sb3_ppodice.common.callbacks.stopping import (
    StopTrainingOnMaxIterations,
    StopTrainingOnRewardLowerBound,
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
