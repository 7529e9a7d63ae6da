"""
The zoo and sweep harness: zoo-format hyperparameters (:mod:`~sb3_ppodice.experiments.config`), the rl-zoo3 wrapper
(:mod:`~sb3_ppodice.experiments.zoo`), ``sb3-ppodice evaluate``, and resumable sweeps of PPODICE vs PPO / TD3 (and any
SB3 algorithm) with statistics, plots and a report, run locally or on Ray. The algorithm never imports it; the command
line is :mod:`sb3_ppodice.experiments.cli`. The sweep names below are imported on first use, so that the config
package needs no more than the core install.
"""

from importlib import import_module
from typing import Any

__all__ = ["EvalSpec", "RunSpec", "SpecError", "SweepSpec", "expand", "load_spec", "parse_spec"]

_HOMES = {"EvalSpec": "spec", "RunSpec": "spec", "SpecError": "spec", "SweepSpec": "spec"}


def __getattr__(name: str) -> Any:
    if name in __all__:
        return getattr(import_module(f"{__name__}.{_HOMES.get(name, 'plan')}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
