"""
Figures for a sweep. Every function takes a matplotlib ``ax``, draws plain data on it and returns it; none creates
figures or touches files (the report does). The step-size study's own are in
:mod:`sb3_ppodice.experiments.stepsize.study_plots`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from sb3_ppodice.experiments.metrics import curve_on_grid

__all__ = [
    "format_timesteps",
    "label_colors",
    "mean_and_standard_error",
    "plot_boxplot",
    "plot_diagnostic",
    "plot_heatmap",
    "plot_intervals",
    "plot_learning_curves",
    "plot_probability_of_improvement",
]

Curve = tuple[ArrayLike, ArrayLike]


def mean_and_standard_error(curves: Sequence[Curve], grid: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    Curves on a common timestep grid: mean and standard error (std ddof=1 / sqrt(n)) over the curves defined
    at each grid point.

    :param curves: ``(timesteps, values)`` per seed
    :param grid: The grid
    :return: ``(mean, standard error, count)`` on the grid (NaN where no curve is defined; SE 0 with one curve)
    """
    g = np.asarray(grid, dtype=np.float64)
    values = np.array([curve_on_grid(x, y, g) for x, y in curves]) if curves else np.full((0, g.size), np.nan)
    count = np.isfinite(values).sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(count > 0, np.nansum(values, axis=0) / np.maximum(count, 1), np.nan)
        centered = np.where(np.isfinite(values), values - mean, 0.0)
        std = np.sqrt(np.sum(centered**2, axis=0) / np.maximum(count - 1, 1))
        sem = np.where(count > 1, std / np.sqrt(np.maximum(count, 1)), np.where(count == 1, 0.0, np.nan))
    return mean, sem, count


def plot_learning_curves(
    ax: Any,
    curves: Mapping[str, Sequence[Curve]],
    n_points: int = 100,
    title: str = "",
    ylabel: str = "return",
    styles: Mapping[str, tuple[Any, str]] | None = None,
) -> Any:
    """
    Learning curves: per label, mean +- standard error across seeds on a common timestep grid.

    :param ax: Matplotlib axes
    :param curves: Label -> ``(timesteps, values)`` per seed
    :param n_points: Grid points (from 0 to the largest timestep)
    :param title: Axes title
    :param ylabel: Y label
    :param styles: Label -> ``(colour, line style)`` (default: matplotlib's cycle)
    :return: ``ax``
    """
    ends = [float(np.max(x)) for runs in curves.values() for x, _ in runs if np.size(x)]
    grid = np.linspace(0.0, max(ends) if ends else 1.0, n_points)
    for label, runs in curves.items():
        mean, sem, _ = mean_and_standard_error(runs, grid)
        color, style = (styles or {}).get(label, (None, "-"))
        (line,) = ax.plot(grid, mean, label=f"{label} (n={len(runs)})", color=color, linestyle=style)
        ax.fill_between(grid, mean - sem, mean + sem, alpha=0.25, color=line.get_color(), linewidth=0)
    ax.set_xlabel("timesteps")
    format_timesteps(ax)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    if curves:
        ax.legend(fontsize="small")
    return ax


def plot_heatmap(
    ax: Any,
    values: ArrayLike,
    row_labels: Sequence[Any],
    col_labels: Sequence[Any],
    row_name: str,
    col_name: str,
    title: str = "",
) -> Any:
    """
    A heatmap with the value written in each cell (e.g. mean final reward over learning rate x batch size).

    :param ax: Matplotlib axes
    :param values: 2-d array ``[row, column]`` (NaN for missing cells)
    :param row_labels: Row tick labels
    :param col_labels: Column tick labels
    :param row_name: Y label
    :param col_name: X label
    :param title: Axes title
    :return: ``ax``
    """
    data = np.asarray(values, dtype=np.float64)
    image = ax.imshow(np.ma.masked_invalid(data), cmap="viridis", aspect="auto")
    ax.set_xticks(range(len(col_labels)), [str(label) for label in col_labels])
    ax.set_yticks(range(len(row_labels)), [str(label) for label in row_labels])
    ax.set_xlabel(col_name)
    ax.set_ylabel(row_name)
    ax.set_title(title)
    finite = data[np.isfinite(data)]
    middle = float(np.mean([finite.min(), finite.max()])) if finite.size else 0.0
    for (row, col), value in np.ndenumerate(data):
        text = "n/a" if not np.isfinite(value) else f"{value:.3g}"
        ax.text(
            col,
            row,
            text,
            ha="center",
            va="center",
            color="black" if np.isfinite(value) and value > middle else "white",
            fontsize="small",
        )
    ax.figure.colorbar(image, ax=ax)
    return ax


def plot_boxplot(ax: Any, data: Mapping[str, ArrayLike], title: str = "", ylabel: str = "final return") -> Any:
    """
    Boxplots with each seed's value drawn on top.

    :param ax: Matplotlib axes
    :param data: Label -> values across seeds
    :param title: Axes title
    :param ylabel: Y label
    :return: ``ax``
    """
    labels = list(data)
    arrays = [np.asarray(data[label], dtype=np.float64) for label in labels]
    ax.boxplot(arrays, showmeans=True)
    ax.set_xticks(range(1, len(labels) + 1), labels, rotation=20, ha="right", fontsize="small")
    for position, values in enumerate(arrays, start=1):
        jitter = np.linspace(-0.08, 0.08, values.size) if values.size > 1 else np.zeros(values.size)
        ax.plot(position + jitter, values, "o", alpha=0.6, markersize=4)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    return ax


def plot_intervals(
    ax: Any, estimates: Mapping[str, tuple[float, tuple[float, float]]], xlabel: str = "IQM", title: str = ""
) -> Any:
    """
    Interval estimates (e.g. IQM with 95 % bootstrap CI) as horizontal bars with the point marked.

    :param ax: Matplotlib axes
    :param estimates: Label -> ``(point, (low, high))``
    :param xlabel: X label
    :param title: Axes title
    :return: ``ax``
    """
    labels = list(estimates)
    for index, label in enumerate(labels):
        point, (low, high) = estimates[label]
        ax.plot([low, high], [index, index], linewidth=6, alpha=0.5, solid_capstyle="butt")
        ax.plot([point], [index], "k|", markersize=14)
    ax.set_yticks(range(len(labels)), labels)
    ax.set_xlabel(xlabel)
    ax.set_title(title)
    return ax


def plot_probability_of_improvement(
    ax: Any, estimates: Mapping[str, tuple[float, tuple[float, float]]], title: str = ""
) -> Any:
    """
    Probability of improvement ``P(X > Y)`` with intervals, and the 0.5 line (no difference).

    :param ax: Matplotlib axes
    :param estimates: Label (``"A vs B"``) -> ``(probability, (low, high))``
    :param title: Axes title
    :return: ``ax``
    """
    plot_intervals(ax, estimates, xlabel="P(X > Y)", title=title)
    ax.axvline(0.5, color="grey", linestyle="--", linewidth=1)
    ax.set_xlim(-0.02, 1.02)
    return ax


def format_timesteps(ax: Any) -> Any:
    """
    Timestep ticks as ``0, 50k, 100k, 1M, 1.5M`` with at most 5 of them (plain numbers run into each other).

    :param ax: Matplotlib axes
    :return: ``ax``
    """
    from matplotlib.ticker import FuncFormatter, MaxNLocator

    def label(value: float, _: Any) -> str:
        if abs(value) >= 1e6:
            return f"{value / 1e6:g}M"
        if abs(value) >= 1e3:
            return f"{value / 1e3:g}k"
        return f"{value:g}"

    ax.xaxis.set_major_locator(MaxNLocator(nbins=5))
    ax.xaxis.set_major_formatter(FuncFormatter(label))
    return ax


def label_colors(labels: Sequence[str], group_of: Mapping[str, str] | None = None) -> dict[str, tuple[Any, str]]:
    """
    One colour per group (e.g. the algorithm) and, within a group, one line style per label, so that every
    label can be told apart and a group keeps its colour across figures.

    :param labels: The labels to draw
    :param group_of: Label -> group (default: each label is its own group)
    :return: Label -> ``(colour, line style)``
    """
    import matplotlib as mpl

    palette = mpl.colormaps["tab10"].colors  # type: ignore[attr-defined]
    styles = ("-", "--", ":", "-.")
    groups: list[str] = []
    seen: dict[str, int] = {}
    result: dict[str, tuple[Any, str]] = {}
    for label in labels:
        group = (group_of or {}).get(label, label)
        if group not in groups:
            groups.append(group)
        index = seen.get(group, 0)
        seen[group] = index + 1
        result[label] = (palette[groups.index(group) % len(palette)], styles[index % len(styles)])
    return result


def plot_diagnostic(
    ax: Any,
    series: Mapping[str, Sequence[Curve]],
    styles: Mapping[str, tuple[Any, str]],
    key: str,
    symlog: bool = False,
) -> Any:
    """
    A diagnostic over time (entropy, KL, clip fraction, PPODICE's divergences), one thin line per run and the
    median over runs in bold, one colour per label (see :func:`label_colors`).

    :param ax: Matplotlib axes
    :param series: Label -> ``(timesteps, values)`` per run
    :param styles: Label -> ``(colour, line style)``
    :param key: The diagnostic's name (y label)
    :param symlog: Symmetric log y axis (divergence estimates span many orders of magnitude)
    :return: ``ax``
    """
    for label, runs in series.items():
        color, style = styles.get(label, ("grey", "-"))
        for x, y in runs:
            ax.plot(x, y, color=color, linestyle=style, alpha=0.25, linewidth=0.7)
        ends = [float(np.max(x)) for x, _ in runs if np.size(x)]
        if ends:
            grid = np.linspace(0.0, max(ends), 60)
            values = np.array([curve_on_grid(x, y, grid) for x, y in runs])
            values = np.where(np.isfinite(values), values, np.nan)
            defined = np.isfinite(values).any(axis=0)
            median = np.full(grid.shape, np.nan)
            median[defined] = np.nanmedian(values[:, defined], axis=0)
            ax.plot(grid, median, color=color, linestyle=style, linewidth=1.8, label=label)
    ax.set_xlabel("timesteps")
    ax.set_ylabel(key, fontsize="small")
    if symlog:
        ax.set_yscale("symlog", linthresh=1e-3)
    format_timesteps(ax)
    if series:
        ax.legend(fontsize="x-small")
    return ax
