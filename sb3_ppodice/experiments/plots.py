"""
Figures for a sweep: each function draws plain data on a matplotlib ``ax`` and returns it (the report makes the
figures and files). The step-size study's own are in :mod:`sb3_ppodice.stepsize.study_plots`.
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
Curves = Mapping[str, Sequence[Curve]]
Styles = Mapping[str, tuple[Any, str]]
Estimates = Mapping[str, tuple[float, tuple[float, float]]]


def _grid(curves: Sequence[Curve], n_points: int) -> np.ndarray | None:
    """``n_points`` from 0 to the curves' last timestep (None without points)."""
    ends = [float(np.max(x)) for x, _ in curves if np.size(x)]
    return np.linspace(0.0, max(ends), n_points) if ends else None


def _timestep_axis(ax: Any, legend_size: str | None) -> None:
    ax.set_xlabel("timesteps")
    format_timesteps(ax)
    if legend_size:
        ax.legend(fontsize=legend_size)


def mean_and_standard_error(curves: Sequence[Curve], grid: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    Mean and standard error (std ddof=1 / sqrt(n)) of curves on a common timestep grid.

    :param curves: ``(timesteps, values)`` per seed
    :param grid: The grid
    :return: ``(mean, standard error, count)`` over the curves defined at each point (NaN where none is; SE 0 with one)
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
    ax: Any, curves: Curves, n_points: int = 100, title: str = "", ylabel: str = "return", styles: Styles | None = None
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
    grid = _grid([curve for runs in curves.values() for curve in runs], n_points)
    grid = np.linspace(0.0, 1.0, n_points) if grid is None else grid
    for label, runs in curves.items():
        mean, sem, _ = mean_and_standard_error(runs, grid)
        color, style = (styles or {}).get(label, (None, "-"))
        (line,) = ax.plot(grid, mean, label=f"{label} (n={len(runs)})", color=color, linestyle=style)
        ax.fill_between(grid, mean - sem, mean + sem, alpha=0.25, color=line.get_color(), linewidth=0)
    ax.set(ylabel=ylabel, title=title)
    _timestep_axis(ax, "small" if curves else None)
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
    ax.set(xlabel=col_name, ylabel=row_name, title=title)
    finite = data[np.isfinite(data)]
    middle = float(np.mean([finite.min(), finite.max()])) if finite.size else 0.0
    for (row, col), value in np.ndenumerate(data):
        defined = np.isfinite(value)
        color = "black" if defined and value > middle else "white"
        ax.text(col, row, f"{value:.3g}" if defined else "n/a", ha="center", va="center", color=color, fontsize="small")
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
    arrays = [np.asarray(values, dtype=np.float64) for values in data.values()]
    ax.boxplot(arrays, showmeans=True)
    ax.set_xticks(range(1, len(arrays) + 1), list(data), rotation=20, ha="right", fontsize="small")
    for position, values in enumerate(arrays, start=1):
        jitter = np.linspace(-0.08, 0.08, values.size) if values.size > 1 else np.zeros(values.size)
        ax.plot(position + jitter, values, "o", alpha=0.6, markersize=4)
    ax.set(ylabel=ylabel, title=title)
    return ax


def plot_intervals(ax: Any, estimates: Estimates, xlabel: str = "IQM", title: str = "") -> Any:
    """
    Interval estimates (e.g. IQM with 95 % bootstrap CI) as horizontal bars with the point marked.

    :param ax: Matplotlib axes
    :param estimates: Label -> ``(point, (low, high))``
    :param xlabel: X label
    :param title: Axes title
    :return: ``ax``
    """
    for index, (point, (low, high)) in enumerate(estimates.values()):
        ax.plot([low, high], [index, index], linewidth=6, alpha=0.5, solid_capstyle="butt")
        ax.plot([point], [index], "k|", markersize=14)
    ax.set_yticks(range(len(estimates)), list(estimates))
    ax.set(xlabel=xlabel, title=title)
    return ax


def plot_probability_of_improvement(ax: Any, estimates: Estimates, title: str = "") -> Any:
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
    Timestep ticks as ``0, 50k, 100k, 1M, 1.5M``, at most 5 of them.

    :param ax: Matplotlib axes
    :return: ``ax``
    """
    from matplotlib.ticker import FuncFormatter, MaxNLocator

    def label(value: float, _: Any) -> str:
        if abs(value) >= 1e6:
            return f"{value / 1e6:g}M"
        return f"{value / 1e3:g}k" if abs(value) >= 1e3 else f"{value:g}"

    ax.xaxis.set_major_locator(MaxNLocator(nbins=5))
    ax.xaxis.set_major_formatter(FuncFormatter(label))
    return ax


def label_colors(labels: Sequence[str], group_of: Mapping[str, str] | None = None) -> dict[str, tuple[Any, str]]:
    """
    One colour per group (e.g. the algorithm) and, within a group, one line style per label.

    :param labels: The labels to draw
    :param group_of: Label -> group (default: each label is its own group)
    :return: Label -> ``(colour, line style)``
    """
    import matplotlib as mpl

    palette = mpl.colormaps["tab10"].colors  # type: ignore[attr-defined]
    styles = ("-", "--", ":", "-.")
    seen: dict[str, int] = {}  # group -> labels so far, in order of first appearance
    result: dict[str, tuple[Any, str]] = {}
    for label in labels:
        group = (group_of or {}).get(label, label)
        seen[group] = seen.get(group, -1) + 1
        result[label] = (palette[list(seen).index(group) % len(palette)], styles[seen[group] % len(styles)])
    return result


def plot_diagnostic(ax: Any, series: Curves, styles: Styles, key: str, symlog: bool = False) -> Any:
    """
    A diagnostic over time (entropy, KL, divergences...): a thin line per run, the median over runs in bold.

    :param ax: Matplotlib axes
    :param series: Label -> ``(timesteps, values)`` per run
    :param styles: Label -> ``(colour, line style)`` (see :func:`label_colors`)
    :param key: The diagnostic's name (y label)
    :param symlog: Symmetric log y axis (divergence estimates span many orders of magnitude)
    :return: ``ax``
    """
    for label, runs in series.items():
        color, style = styles.get(label, ("grey", "-"))
        for x, y in runs:
            ax.plot(x, y, color=color, linestyle=style, alpha=0.25, linewidth=0.7)
        grid = _grid(runs, 60)
        if grid is not None:
            values = np.array([curve_on_grid(x, y, grid) for x, y in runs])
            values = np.where(np.isfinite(values), values, np.nan)
            defined = np.isfinite(values).any(axis=0)
            median = np.full(grid.shape, np.nan)
            median[defined] = np.nanmedian(values[:, defined], axis=0)
            ax.plot(grid, median, color=color, linestyle=style, linewidth=1.8, label=label)
    if symlog:
        ax.set_yscale("symlog", linthresh=1e-3)
    ax.set_ylabel(key, fontsize="small")
    _timestep_axis(ax, "x-small" if series else None)
    return ax
