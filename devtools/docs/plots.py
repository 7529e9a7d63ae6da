"""What the generated figures share: an empty axis for a panel not yet run, and one legend below the grid."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def not_run_yet(ax: Any) -> None:
    """Mark an axis whose panel has not run: a grey note, no ticks (no empty log axes)."""
    ax.text(0.5, 0.5, "not run yet", ha="center", va="center", fontsize=8, color="0.4", transform=ax.transAxes)
    ax.set_xticks([])
    ax.set_yticks([])


def save_with_legend(fig: Any, axes: Any, path: Path, xlabel: str, ncol: int, bottom: float) -> Path:
    """
    Put the first axis's legend that has entries below the grid, label the x axis, and write the figure.

    :param bottom: The figure's height share kept for the legend and the label
    """
    import matplotlib.pyplot as plt

    legend = next((found for found in (ax.get_legend_handles_labels() for ax in axes.flat) if found[0]), None)
    if legend is not None:
        fig.legend(*legend, loc="lower center", ncol=ncol, fontsize=7, frameon=False, markerscale=3)
    fig.supxlabel(xlabel, fontsize=8, y=bottom - 0.03)
    fig.tight_layout(rect=(0, bottom, 1, 1))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
