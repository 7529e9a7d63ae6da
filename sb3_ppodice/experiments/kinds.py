"""
Sweep spec kinds as plug-ins, found by dotted module name (the harness never imports a study: no import cycle):
:data:`STUDY_KINDS` run on the per-run harness (:class:`StudyKind`); :data:`ENGINES` have their own engine
(:class:`EngineKind`), to which ``sb3-ppodice sweep run / report`` hand such specs and folders over whole.
"""

from __future__ import annotations

import argparse
import importlib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Protocol, cast

from pydantic import BaseModel

__all__ = ["ENGINES", "STUDY_KINDS", "EngineKind", "StudyKind", "engine", "study"]

STUDY_KINDS: dict[str, str] = {"stepsize_study": "sb3_ppodice.experiments.stepsize.study"}
ENGINES: dict[str, str] = {"stepsize_batched": "sb3_ppodice.experiments.stepsize.batched.run"}


class StudyKind(Protocol):
    """The hooks a study kind gives the per-run harness (parse, expand, plan, report)."""

    #: The typed model of the spec's ``study`` block (``sb3-ppodice sweep schema --kind ...``)
    SCHEMA: type[BaseModel]

    def complete_spec(self, spec: dict[str, Any], source: str | None) -> tuple[dict[str, Any], dict[str, Any]]:
        """:return: The spec completed from its ``study`` block (envs, thresholds, ...), and the validated block"""

    def check_study_algorithms(self, algorithms: Mapping[str, Mapping[str, Any]], source: str | None) -> None:
        """Reject algorithm entries the study cannot run (raises ``SpecError``)."""

    def expand_study(self, sweep: Any, overrides: Mapping[str, Mapping[str, Any]] | None) -> list[Any]:
        """:return: The study's runs (``RunSpec``) of a ``SweepSpec`` (not imported here: the spec module imports this one)"""

    def study_plan_lines(self, sweep: Any, runs: Sequence[Any]) -> list[str]:
        """:return: Extra lines for the dry-run plan"""

    def add_report_section(self, doc: Any, tables: Any, out_dir: str | Path) -> tuple[list[Path], dict[str, Path]]:
        """:return: The section's figures and table files, after adding it to the report ``doc``"""


class EngineKind(Protocol):
    """A kind with its own engine: it takes over ``sweep run`` and ``sweep report``."""

    #: The typed model of the whole spec file (``sb3-ppodice sweep schema --kind ...``)
    SCHEMA: type[BaseModel]

    def run_command(self, args: argparse.Namespace) -> int:
        """:return: The exit code of ``sb3-ppodice sweep run`` for such a spec"""

    def report_command(self, out_dir: Path) -> int:
        """:return: The exit code of ``sb3-ppodice sweep report`` for such a folder"""


def study(kind: Any) -> StudyKind | None:
    """:return: The plug-in module of a harness study kind, or None for a plain sweep (or an unknown kind)"""
    if isinstance(kind, str) and kind in STUDY_KINDS:
        return cast(StudyKind, importlib.import_module(STUDY_KINDS[kind]))
    return None


def engine(kind: Any) -> EngineKind | None:
    """:return: The module of a kind with its own engine, or None for the per-run harness"""
    if isinstance(kind, str) and kind in ENGINES:
        return cast(EngineKind, importlib.import_module(ENGINES[kind]))
    return None
