"""The step-size study's report section: its findings in words, tables and figures (:mod:`.study_plots`)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from sb3_ppodice.stepsize.study_plots import study_figures
from sb3_ppodice.stepsize.study_tables import StudyTables, collect_study, save_study_tables

__all__ = ["add_report_section", "study_findings"]

_RUN_COLUMNS = ["algo", "optimizer", "parameterisation", "learning_rate", "seed", "status", "success", "censored"]


def _fmt(value: Any, digits: int = 3) -> str:
    number = float(value)
    if math.isnan(number):
        return "n/a"
    if math.isinf(number):
        return "censored"
    return f"{number:.{digits}g}"


def study_findings(study: StudyTables) -> list[str]:
    """
    :param study: From :func:`collect_study`
    :return: One sentence per algorithm x optimiser x parameterisation: the fastest step size and where (whether)
        a cliff appears
    """
    lines = []
    for row in study.cliffs.itertuples():
        cell = f"**{row.algo} / {row.optimizer} / {row.parameterisation}**"
        cell_rows = study.summary[["algo", "optimizer", "parameterisation"]] == [row.algo, row.optimizer, row.parameterisation]
        part = study.summary[cell_rows.all(axis=1)]
        reached = f"{int(part['n_success'].sum())}/{int(part['n_ok'].sum())} finished runs reached the threshold"
        if math.isnan(row.best_learning_rate):
            lines.append(f"{cell}: {reached}; no step size reached it for half of its seeds: no optimum, no cliff to see.")
            continue
        text = (
            f"{cell}: {reached}; fastest at step size {_fmt(row.best_learning_rate, 4)} "
            f"(median {_fmt(row.best_median_iterations)} iterations, final entropy "
            f"{_fmt(row.best_mean_final_entropy_normalized)} of the maximum)"
        )
        if math.isnan(row.cliff_learning_rate):
            text += "; no larger step size fails for half of its seeds: no cliff within the range."
        else:
            text += (
                f"; cliff at {_fmt(row.cliff_learning_rate, 4)}: {_fmt(row.cliff_success_rate * 100, 3)} % of the seeds "
                f"reach the threshold, mean final return {_fmt(row.cliff_mean_final_return)}, final entropy "
                f"{_fmt(row.cliff_mean_final_entropy_normalized)} of the maximum."
            )
        lines.append(text)
    return lines or ["No finished runs yet."]


def add_report_section(doc: Any, tables: Any, out_dir: str | Path) -> tuple[list[Path], dict[str, Path]]:
    """
    Add the step-size study's section to a sweep report: findings, tables (``tables/study_*``), figures
    (``figures/study_*.png``).

    :param doc: The report document (``heading``, ``text``, ``table``, ``figure``)
    :param tables: The sweep's :class:`~sb3_ppodice.experiments.collect.Tables`
    :param out_dir: The sweep folder
    :return: ``(figures, table files)``
    """
    out_dir = Path(out_dir)
    study = collect_study(out_dir, tables)
    files = save_study_tables(study, out_dir / "tables")
    settings = dict(tables.settings.get("study") or {})
    doc.heading("Step-size study")
    steps = settings.get("step_sizes", {})
    cap = settings.get("max_iterations")
    doc.text(
        f"{len(study.runs)} runs: algorithms x optimisers {settings.get('optimizers')} x parameterisations "
        f"{settings.get('parameterisations')} x {steps.get('n')} step sizes drawn log-uniformly in "
        f"[{steps.get('low')}, {steps.get('high')}] (seed {settings.get('seed')}) x seeds. A run succeeds when "
        f"mean - 3 sd / sqrt(n) of its last n = {settings.get('n_episodes')} training returns reaches "
        f"{settings.get('threshold')}; otherwise it is censored at "
        f"{f'{cap} iterations or ' if cap else ''}the timestep cap (its time to threshold is only known to exceed "
        "what it ran). Median times count censored runs as infinite ('censored' below). The cliff is the first step "
        "size above the fastest one at which fewer than half of the seeds reach the threshold."
    )
    doc.heading("Findings", 3)
    for line in study_findings(study):
        doc.text(line)
    doc.heading("Per step size", 3)
    doc.table(study.summary)
    doc.heading("Per run", 3)
    outcome_columns = ["iterations_to_threshold", "steps_to_threshold", "final_return", "final_entropy_normalized"]
    doc.table(study.runs, [*_RUN_COLUMNS, *outcome_columns])
    figures: list[Path] = []
    if len(study.runs) and study.runs["status"].eq("ok").any():
        for path, caption in study_figures(study, out_dir / "figures"):
            doc.figure(path, caption)
            figures.append(path)
    return figures, files
