"""
The step-size study's report section: its figures (drawn by :mod:`sb3_ppodice.experiments.stepsize.study_plots`),
its tables and the findings in words.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pandas as pd

from sb3_ppodice.experiments.stepsize.study_tables import StudyTables, collect_study, save_study_tables

__all__ = ["add_report_section", "study_findings"]


def _cells(runs: pd.DataFrame) -> list[tuple[str, str]]:
    return sorted({(str(row.optimizer), str(row.parameterisation)) for row in runs.itertuples()})


def _study_figures(study: StudyTables, folder: Path) -> list[tuple[Path, str]]:
    """The four figures of the study, as PNG files in ``folder``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sb3_ppodice.experiments.stepsize import study_plots

    folder.mkdir(parents=True, exist_ok=True)
    runs = study.runs[study.runs["status"] == "ok"]
    algos = sorted(runs["algo"].unique())
    cells = _cells(runs)
    written: list[tuple[Path, str]] = []

    def save(fig: Any, name: str, caption: str) -> None:
        path = folder / f"{name}.png"
        fig.tight_layout()
        fig.savefig(path, dpi=90)
        plt.close(fig)
        written.append((path, caption))

    def grid(n_rows: int) -> tuple[Any, Any]:
        return plt.subplots(
            n_rows, len(cells), figsize=(3.8 * len(cells), 3.1 * n_rows), squeeze=False, sharex=True, sharey=False
        )

    fig, axes = grid(len(algos))
    for i, algo in enumerate(algos):
        for j, (optimizer, parameterisation) in enumerate(cells):
            part = runs[(runs.algo == algo) & (runs.optimizer == optimizer) & (runs.parameterisation == parameterisation)]
            study_plots.plot_iterations_to_threshold(
                axes[i][j],
                part["learning_rate"],
                part["iterations_to_threshold"],
                part["success"],
                title=f"{algo} / {optimizer} / {parameterisation}",
            )
    save(
        fig,
        "study_iterations",
        "Iterations to threshold vs step size (log-log); failures are censored at the iterations they ran",
    )

    for name, column, ylabel, caption in (
        ("study_final_return", "final_return", "final return (mean of the last n)", "Final training return vs step size"),
        (
            "study_final_entropy",
            "final_entropy_normalized",
            "final entropy / max entropy",
            "Final discretised entropy (normalised) vs step size, per algorithm",
        ),
    ):
        fig, axes = grid(1)
        for j, (optimizer, parameterisation) in enumerate(cells):
            part = runs[(runs.optimizer == optimizer) & (runs.parameterisation == parameterisation)]
            series = {
                algo: (group["learning_rate"].to_numpy(float), group[column].to_numpy(float))
                for algo, group in part.groupby("algo", sort=True)
            }
            draw = study_plots.plot_final_return if column == "final_return" else study_plots.plot_final_entropy
            draw(axes[0][j], series, title=f"{optimizer} / {parameterisation}", ylabel=ylabel)
        save(fig, name, caption + " (one dot per seed, line: median)")

    fig, axes = grid(len(algos))
    entropy = study.entropy
    for i, algo in enumerate(algos):
        for j, (optimizer, parameterisation) in enumerate(cells):
            part = entropy[
                (entropy.algo == algo) & (entropy.optimizer == optimizer) & (entropy.parameterisation == parameterisation)
            ]
            traces = [
                (
                    float(group["learning_rate"].iloc[0]),
                    group["iteration"].to_numpy(float),
                    group["entropy_normalized"].to_numpy(float),
                )
                for _, group in part.groupby("run_id", sort=True)
            ]
            study_plots.plot_entropy_traces(axes[i][j], traces, title=f"{algo} / {optimizer} / {parameterisation}")
    save(fig, "study_entropy", "Discretised entropy (normalised) over iterations, one line per run, coloured by step size")
    return written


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
        a cliff appears, in plain words
    """
    lines = []
    for row in study.cliffs.itertuples():
        cell = f"**{row.algo} / {row.optimizer} / {row.parameterisation}**"
        part = study.summary[
            (study.summary.algo == row.algo)
            & (study.summary.optimizer == row.optimizer)
            & (study.summary.parameterisation == row.parameterisation)
        ]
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
    Add the step-size study's section to a sweep report: its findings, tables and four figures (written to
    ``figures/study_*.png``; the tables to ``tables/study_*``).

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
    doc.table(
        study.runs,
        [
            "algo",
            "optimizer",
            "parameterisation",
            "learning_rate",
            "seed",
            "status",
            "success",
            "censored",
            "iterations_to_threshold",
            "steps_to_threshold",
            "final_return",
            "final_entropy_normalized",
        ],
    )
    figures: list[Path] = []
    if len(study.runs) and study.runs["status"].eq("ok").any():
        for path, caption in _study_figures(study, out_dir / "figures"):
            doc.figure(path, caption)
            figures.append(path)
    return figures, files
