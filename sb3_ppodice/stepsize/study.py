"""
The per-run step-size study, a plug-in kind of the harness (``kind: stepsize_study``): the hooks of
:class:`~sb3_ppodice.experiments.kinds.StudyKind` and the public names of ``study_spec``, ``study_tables``, ``study_report``.
"""

from sb3_ppodice.stepsize.study_report import add_report_section, study_findings
from sb3_ppodice.stepsize.study_spec import (
    OPTIMIZERS,
    check_study_algorithms,
    complete_spec,
    expand_study,
    log_uniform_step_sizes,
    study_plan_lines,
)
from sb3_ppodice.stepsize.study_spec import StudyBlock as SCHEMA
from sb3_ppodice.stepsize.study_tables import StudyTables, find_cliffs, outcomes, summarise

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
