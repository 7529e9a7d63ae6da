"""The step-size study's four figures, from its tables: panels of algorithm (or all) x optimiser / parameterisation."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sb3_ppodice.stepsize.study_tables import StudyTables

__all__ = ["study_figures"]

_DOTS = " (one dot per seed, line: median)"
_CAPTIONS = {
    "study_iterations": "Iterations to threshold vs step size (log-log); failures are censored at the iterations they ran",
    "study_final_return": "Final training return vs step size" + _DOTS,
    "study_final_entropy": "Final discretised entropy (normalised) vs step size, per algorithm" + _DOTS,
    "study_entropy": "Discretised entropy (normalised) over iterations, one line per run, coloured by step size",
}
#: The figures of one final value per run (all algorithms in each panel): name -> (column, y label)
_FINAL = {
    "study_final_return": ("final_return", "final return (mean of the last n)"),
    "study_final_entropy": ("final_entropy_normalized", "final entropy / max entropy"),
}


def _iterations(ax: Any, runs: pd.DataFrame, title: str) -> None:
    """Iterations to threshold vs step size (log-log), a marker per run: reached, or censored at the iterations run."""
    x = runs["learning_rate"].to_numpy(np.float64)
    y = runs["iterations_to_threshold"].to_numpy(np.float64)
    reached = runs["success"].to_numpy(bool)
    shown = np.isfinite(x) & np.isfinite(y) & (x > 0) & (y > 0)
    for mask, color, marker, label in (
        (shown & reached, "tab:blue", "o", "reached"),
        (shown & ~reached, "tab:red", "^", "not reached (censored at the cap)"),
    ):
        if mask.any():
            ax.scatter(x[mask], y[mask], color=color, marker=marker, s=22, alpha=0.8, label=f"{label} (n={mask.sum()})")
    ax.set(xscale="log", yscale="log", xlabel="step size", ylabel="iterations to threshold")
    ax.set_title(title, fontsize="small")
    if shown.any():
        ax.legend(fontsize="x-small")


def _final_values(ax: Any, runs: pd.DataFrame, title: str, column: str, ylabel: str) -> None:
    """``column`` vs step size (log x) per algorithm: a dot per run and a line through the medians."""
    algos = runs.groupby("algo")
    for algo, group in algos:
        x = group["learning_rate"].to_numpy(np.float64)
        y = group[column].to_numpy(np.float64)
        keep = np.isfinite(x) & np.isfinite(y) & (x > 0)
        x, y = x[keep], y[keep]
        if not x.size:
            continue
        (points,) = ax.plot(x, y, "o", alpha=0.5, markersize=4)
        grid = np.unique(x)
        ax.plot(grid, [np.median(y[x == value]) for value in grid], "-", color=points.get_color(), label=algo)
    ax.set(xscale="log", xlabel="step size", ylabel=ylabel)
    ax.set_title(title, fontsize="small")
    if algos.ngroups:
        ax.legend(fontsize="x-small")


def _entropy_traces(ax: Any, entropy: pd.DataFrame, title: str) -> None:
    """Normalised entropy over iterations, a line per run, coloured by its step size (log colour map, colour bar)."""
    import matplotlib as mpl

    runs = [(float(run["learning_rate"].iloc[0]), run) for _, run in entropy.groupby("run_id", sort=True)]
    sizes = [size for size, _ in runs if np.isfinite(size) and size > 0]
    low, high = (min(sizes), max(sizes)) if sizes else (1.0, 10.0)
    norm = mpl.colors.LogNorm(low, high if high > low else low * 1.0001)
    cmap = mpl.colormaps["viridis"]
    for size, run in runs:
        color = cmap(norm(size)) if np.isfinite(size) and size > 0 else "grey"
        x, y = run["iteration"].to_numpy(np.float64), run["entropy_normalized"].to_numpy(np.float64)
        ax.plot(x, y, color=color, alpha=0.7, linewidth=1)
    ax.set(xlabel="iteration", ylabel="entropy / max entropy")
    ax.set_title(title, fontsize="small")
    mappable = mpl.cm.ScalarMappable(norm=norm, cmap=cmap)
    mappable.set_array([])
    ax.figure.colorbar(mappable, ax=ax, label="step size")


def _rows(frame: pd.DataFrame, **values: Any) -> pd.DataFrame:
    """:return: The rows of ``frame`` with these values (column -> value)"""
    return frame[(frame[list(values)] == pd.Series(values)).all(axis=1)]


def study_figures(study: StudyTables, folder: Path) -> list[tuple[Path, str]]:
    """
    Draw the study's four figures from its finished runs.

    :param study: From :func:`~sb3_ppodice.stepsize.study_tables.collect_study`
    :param folder: Where to write them as ``study_*.png`` (created)
    :return: ``(file, caption)`` per figure
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder.mkdir(parents=True, exist_ok=True)
    runs = study.runs[study.runs["status"] == "ok"]
    per_algo = [{"algo": algo} for algo in sorted(runs["algo"].unique())]
    cells = sorted({(str(row.optimizer), str(row.parameterisation)) for row in runs.itertuples()})
    written: list[tuple[Path, str]] = []
    for name, caption in _CAPTIONS.items():
        rows = [{}] if name in _FINAL else per_algo
        fig, axes = plt.subplots(
            len(rows), len(cells), figsize=(3.8 * len(cells), 3.1 * len(rows)), squeeze=False, sharex=True, sharey=False
        )
        frame = study.entropy if name == "study_entropy" else runs
        for i, keys in enumerate(rows):
            for j, (optimizer, parameterisation) in enumerate(cells):
                ax, title = axes[i][j], " / ".join([*keys.values(), optimizer, parameterisation])
                part = _rows(frame, **keys, optimizer=optimizer, parameterisation=parameterisation)
                if name == "study_iterations":
                    _iterations(ax, part, title)
                elif name == "study_entropy":
                    _entropy_traces(ax, part, title)
                else:
                    _final_values(ax, part, title, *_FINAL[name])
        path = folder / f"{name}.png"
        fig.tight_layout()
        fig.savefig(path, dpi=90)
        plt.close(fig)
        written.append((path, caption))
    return written
