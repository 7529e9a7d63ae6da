"""
The per-run step-size study as a plug-in kind of the harness (``kind: stepsize_study``): the hooks of
:class:`~sb3_ppodice.experiments.kinds.StudyKind` and the study's public names, from ``study_spec`` (the spec block
and its expansion), ``study_tables`` (outcomes, summaries, cliffs) and ``study_report`` (the report section).
"""

from sb3_ppodice.experiments.stepsize.study_report import add_report_section, study_findings
from sb3_ppodice.experiments.stepsize.study_spec import (
    OPTIMIZERS,
    StudyBlock as SCHEMA,
    check_study_algorithms,
    complete_spec,
    expand_study,
    log_uniform_step_sizes,
    study_plan_lines,
)
from sb3_ppodice.experiments.stepsize.study_tables import StudyTables, find_cliffs, outcomes, summarise

__all__ = [
    "OPTIMIZERS",
    "SCHEMA",
    "StudyTables",
    "add_report_section",
    "check_study_algorithms",
    "complete_spec",
    "expand_study",
    "find_cliffs",
    "log_uniform_step_sizes",
    "outcomes",
    "study_findings",
    "study_plan_lines",
    "summarise",
]
