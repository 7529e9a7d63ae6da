"""
The comparison harness: resumable sweeps of PPODICE vs PPO / TD3 (and any SB3 algorithm), with statistics, plots and
a report, run locally or on Ray. The algorithm package never imports it; the command line is :mod:`sb3_ppodice.cli`.
"""

from sb3_ppodice.experiments.spec import EvalSpec, RunSpec, SpecError, SweepSpec
from sb3_ppodice.experiments.plan import expand, load_spec, parse_spec

__all__ = ["EvalSpec", "RunSpec", "SpecError", "SweepSpec", "expand", "load_spec", "parse_spec"]
