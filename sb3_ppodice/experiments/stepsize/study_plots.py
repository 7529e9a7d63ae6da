"""
The step-size study's figures: iterations to threshold, final values vs step size, and the entropy over iterations.
Every function takes a matplotlib ``ax``, draws plain data on it and returns it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["plot_entropy_traces", "plot_final_values", "plot_iterations_to_threshold"]


def plot_iterations_to_threshold(
    ax: Any, step_sizes: ArrayLike, iterations: ArrayLike, success: ArrayLike, title: str = ""
) -> Any:
    """
    Iterations to threshold vs step size (log-log), one marker per run, coloured by outcome.

    :param ax: Matplotlib axes
    :param step_sizes: Step size of each run
    :param iterations: Iterations to threshold (success) or iterations run (censored); NaN: not drawn
    :param success: Whether each run reached the threshold
    :param title: Axes title
    :return: ``ax``
    """
    x = np.asarray(step_sizes, dtype=np.float64)
    y = np.asarray(iterations, dtype=np.float64)
    reached = np.asarray(success, dtype=bool)
    shown = np.isfinite(x) & np.isfinite(y) & (x > 0) & (y > 0)
    for mask, color, marker, label in (
        (shown & reached, "tab:blue", "o", "reached"),
        (shown & ~reached, "tab:red", "^", "not reached (censored at the cap)"),
    ):
        if mask.any():
            ax.scatter(x[mask], y[mask], color=color, marker=marker, s=22, alpha=0.8, label=f"{label} (n={mask.sum()})")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("step size")
    ax.set_ylabel("iterations to threshold")
    ax.set_title(title, fontsize="small")
    if shown.any():
        ax.legend(fontsize="x-small")
    return ax


def plot_final_values(ax: Any, series: Mapping[str, tuple[ArrayLike, ArrayLike]], title: str = "", ylabel: str = "") -> Any:
    """
    A final value (return, entropy) vs step size (log x): one dot per run and a line through the medians, per label.

    :param ax: Matplotlib axes
    :param series: Label (e.g. the algorithm) -> ``(step sizes, values)`` of its runs
    :param title: Axes title
    :param ylabel: Y label
    :return: ``ax``
    """
    for label, (step_sizes, values) in series.items():
        x = np.asarray(step_sizes, dtype=np.float64)
        y = np.asarray(values, dtype=np.float64)
        keep = np.isfinite(x) & np.isfinite(y) & (x > 0)
        x, y = x[keep], y[keep]
        if not x.size:
            continue
        (points,) = ax.plot(x, y, "o", alpha=0.5, markersize=4)
        grid = np.unique(x)
        ax.plot(grid, [np.median(y[x == value]) for value in grid], "-", color=points.get_color(), label=label)
    ax.set_xscale("log")
    ax.set_xlabel("step size")
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize="small")
    if series:
        ax.legend(fontsize="x-small")
    return ax


def plot_entropy_traces(ax: Any, traces: Sequence[tuple[float, ArrayLike, ArrayLike]], title: str = "") -> Any:
    """
    Normalised entropy over iterations, one line per run, coloured by its step size (log colour map, with a colour bar).

    :param ax: Matplotlib axes
    :param traces: ``(step size, iterations, entropies)`` per run
    :param title: Axes title
    :return: ``ax``
    """
    import matplotlib as mpl

    sizes = [float(size) for size, _, _ in traces if np.isfinite(size) and size > 0]
    low, high = (min(sizes), max(sizes)) if sizes else (1.0, 10.0)
    norm = mpl.colors.LogNorm(low, high if high > low else low * 1.0001)
    cmap = mpl.colormaps["viridis"]
    for size, x, y in traces:
        color = cmap(norm(size)) if np.isfinite(size) and size > 0 else "grey"
        ax.plot(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64), color=color, alpha=0.7, linewidth=1)
    ax.set_xlabel("iteration")
    ax.set_ylabel("entropy / max entropy")
    ax.set_title(title, fontsize="small")
    mappable = mpl.cm.ScalarMappable(norm=norm, cmap=cmap)
    mappable.set_array([])
    ax.figure.colorbar(mappable, ax=ax, label="step size")
    return ax
