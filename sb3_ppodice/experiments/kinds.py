"""
Sweep spec kinds as plug-ins, found by dotted module name (so that the harness never imports a study, and no
import cycle runs through it).

* :data:`STUDY_KINDS`: kinds that run on the per-run harness. Their module provides ``parse_study_block(data,
  source)``, ``check_study_algorithms(algorithms, source)``, ``expand_study(sweep, overrides)``,
  ``study_plan_lines(sweep, runs)`` and ``add_report_section(doc, tables, out_dir)``.
* :data:`ENGINES`: kinds with their own engine. Their module provides ``run_command(args)`` and
  ``report_command(folder)``; ``sb3-ppodice sweep run / report`` hand such specs and folders over whole.
"""

import importlib
from types import ModuleType
from typing import Any

__all__ = ["ENGINES", "STUDY_KINDS", "engine", "study"]

STUDY_KINDS: dict[str, str] = {"stepsize_study": "sb3_ppodice.experiments.study"}
ENGINES: dict[str, str] = {"stepsize_batched": "sb3_ppodice.experiments.stepsize.batched.run"}


def study(kind: Any) -> ModuleType | None:
    """:return: The plug-in module of a harness study kind, or None for a plain sweep (or an unknown kind)"""
    return importlib.import_module(STUDY_KINDS[kind]) if isinstance(kind, str) and kind in STUDY_KINDS else None


def engine(kind: Any) -> ModuleType | None:
    """:return: The module of a kind with its own engine, or None for the per-run harness"""
    return importlib.import_module(ENGINES[kind]) if isinstance(kind, str) and kind in ENGINES else None
