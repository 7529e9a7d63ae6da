"""
The comparison harness: resumable sweeps of PPODICE vs PPO / TD3 (and any SB3 algorithm), with statistics,
plots and a report. Local subprocesses by default, Ray for clusters. The algorithm package never imports it.

Modules: :mod:`.spec` (the typed spec models, ``RunSpec`` and its hash), :mod:`.spec_checks` (what a bad spec is
told), :mod:`.plan` (spec file -> runs, the dry run), :mod:`.kinds` (study kinds as plug-ins: :mod:`.stepsize`),
:mod:`.layout` (the run and sweep folders), :mod:`.train` (``train_one``), :mod:`.runner` (local executor),
:mod:`.ray_executor`, :mod:`.progress`, :mod:`.collect` (run folders -> tables), :mod:`.metrics` and :mod:`.stats`
(pure functions), :mod:`.analysis`, :mod:`.plots` (functions taking an ``ax``), :mod:`.report`,
:mod:`.report_figures` and :mod:`.document` (markdown / HTML). The command line is :mod:`sb3_ppodice.cli`.
"""

from sb3_ppodice.experiments.spec import EvalSpec, RunSpec, SpecError, SweepSpec
from sb3_ppodice.experiments.plan import expand, load_spec, parse_spec

__all__ = ["EvalSpec", "RunSpec", "SpecError", "SweepSpec", "expand", "load_spec", "parse_spec"]
