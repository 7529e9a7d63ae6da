"""
Sweep spec kinds as plug-ins. A package declares its kinds as entry points in its metadata, the standard plug-in
mechanism of Python packaging, so the harness imports no study and holds no table of them:

* group :data:`STUDY_GROUP`: kinds run on the per-run harness; the object (a module or any object) has the hooks of
  :class:`StudyKind`;
* group :data:`ENGINE_GROUP`: kinds with an engine of their own, to which ``sb3-ppodice sweep run / report`` hand such
  specs and folders over whole; the object has the hooks of :class:`EngineKind`.

This package declares its step-size study's two kinds in ``setup.cfg`` (``[options.entry_points]``). A plug-in is
checked against its protocol when it is loaded, and refused by name when a hook is missing.
"""

from __future__ import annotations

import argparse
import functools
from collections.abc import Mapping, Sequence
from importlib.metadata import EntryPoint, entry_points
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, cast, runtime_checkable

from pydantic import BaseModel

if TYPE_CHECKING:  # the spec module imports this one
    from sb3_ppodice.experiments.collect import Tables
    from sb3_ppodice.experiments.document import Document
    from sb3_ppodice.experiments.spec import RunSpec, SweepSpec

__all__ = [
    "ENGINE_GROUP",
    "STUDY_GROUP",
    "EngineKind",
    "StudyKind",
    "engine",
    "engine_kinds",
    "harness_kinds",
    "study",
    "study_kinds",
]

#: The entry-point group of the kinds that run on the per-run harness
STUDY_GROUP = "sb3_ppodice.study_kinds"
#: The entry-point group of the kinds with an engine of their own
ENGINE_GROUP = "sb3_ppodice.engine_kinds"


@runtime_checkable
class StudyKind(Protocol):
    """The hooks a study kind gives the per-run harness (parse, expand, plan, report)."""

    #: The typed model of the spec's ``study`` block (``sb3-ppodice sweep schema --kind ...``)
    SCHEMA: type[BaseModel]

    def complete_spec(self, spec: dict[str, Any], source: str | None) -> tuple[dict[str, Any], dict[str, Any]]:
        """:return: The spec completed from its ``study`` block (envs, thresholds, ...), and the validated block"""

    def check_study_algorithms(self, algorithms: Mapping[str, Mapping[str, Any]], source: str | None) -> None:
        """Reject algorithm entries the study cannot run (raises ``SpecError``)."""

    def expand_study(self, sweep: SweepSpec, overrides: Mapping[str, Mapping[str, Any]] | None) -> list[RunSpec]:
        """:return: The study's runs of a spec of its kind"""

    def study_plan_lines(self, sweep: SweepSpec, runs: Sequence[RunSpec]) -> list[str]:
        """:return: Extra lines for the dry-run plan"""

    def add_report_section(self, doc: Document, tables: Tables, out_dir: str | Path) -> tuple[list[Path], dict[str, Path]]:
        """:return: The section's figures and table files, after adding it to the report ``doc``"""


@runtime_checkable
class EngineKind(Protocol):
    """A kind with its own engine: it takes over ``sweep run`` and ``sweep report``."""

    #: The typed model of the whole spec file (``sb3-ppodice sweep schema --kind ...``)
    SCHEMA: type[BaseModel]

    def run_command(self, args: argparse.Namespace) -> int:
        """
        :param args: ``sweep run``'s arguments; ``args.only`` (None or the ``--only`` values) must be honoured or
            refused by name, never ignored
        :return: The exit code of ``sb3-ppodice sweep run`` for such a spec
        """

    def report_command(self, out_dir: Path) -> int:
        """:return: The exit code of ``sb3-ppodice sweep report`` for such a folder"""


@functools.cache
def _points(group: str) -> tuple[EntryPoint, ...]:
    """The group's entry points, read from the installed metadata once per process."""
    return tuple(entry_points(group=group))


def study_kinds() -> tuple[str, ...]:
    """:return: The names of the installed study kinds (nothing is imported)"""
    return tuple(sorted(point.name for point in _points(STUDY_GROUP)))


def harness_kinds() -> tuple[str, ...]:
    """:return: The kinds the per-run harness runs: a plain grid sweep, and the installed study kinds"""
    return ("sweep", *study_kinds())


def engine_kinds() -> tuple[str, ...]:
    """:return: The names of the installed kinds with an engine of their own (nothing is imported)"""
    return tuple(sorted(point.name for point in _points(ENGINE_GROUP)))


def _load(group: str, kind: object, protocol: type) -> Any:
    if not isinstance(kind, str):
        return None
    points = [point for point in _points(group) if point.name == kind]
    if not points:
        return None
    plugin = points[0].load()
    if not isinstance(plugin, protocol):
        missing = [name for name in (*protocol.__annotations__, *_hook_names(protocol)) if not hasattr(plugin, name)]
        raise TypeError(f"the {group} entry point {kind!r} ({points[0].value}) lacks {protocol.__name__}'s {missing}")
    return plugin


def _hook_names(protocol: type) -> list[str]:
    return [name for name, member in vars(protocol).items() if callable(member) and not name.startswith("_")]


def study(kind: object) -> StudyKind | None:
    """
    :param kind: A spec's ``kind``
    :return: The installed study kind of that name, or None (a plain sweep, an engine's kind or an unknown name)
    :raises TypeError: If the installed plug-in lacks a hook
    """
    return cast("StudyKind | None", _load(STUDY_GROUP, kind, StudyKind))


def engine(kind: object) -> EngineKind | None:
    """
    :param kind: A spec's ``kind``
    :return: The installed engine kind of that name, or None (a harness kind or an unknown name)
    :raises TypeError: If the installed plug-in lacks a hook
    """
    return cast("EngineKind | None", _load(ENGINE_GROUP, kind, EngineKind))
