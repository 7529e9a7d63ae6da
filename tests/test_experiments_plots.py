"""Plot functions take an ax, draw on it and return it; the markdown table renders NaN and floats."""

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest

from sb3_ppodice.experiments import plots
from sb3_ppodice.experiments.report import markdown_table

CURVES = {"ppo": [([0, 10, 20], [1.0, 2.0, 3.0]), ([0, 10, 20], [2.0, 2.0, 4.0])], "ppodice": [([0, 20], [0.0, 5.0])]}


@pytest.mark.parametrize(
    "draw",
    [
        lambda ax: plots.plot_learning_curves(ax, CURVES),
        lambda ax: plots.plot_heatmap(ax, [[1.0, np.nan], [3.0, 4.0]], [1e-4, 3e-4], [64, 256], "learning_rate", "batch_size"),
        lambda ax: plots.plot_boxplot(ax, {"ppo": [1.0, 2.0, 3.0], "ppodice": [2.0, 2.5]}),
        lambda ax: plots.plot_intervals(ax, {"ppo": (1.0, (0.5, 1.5)), "ppodice": (2.0, (1.0, 3.0))}),
        lambda ax: plots.plot_probability_of_improvement(ax, {"ppo > ppodice": (0.3, (0.1, 0.6))}),
        lambda ax: plots.plot_diagnostic(ax, CURVES, {"ppo": 1e-3, "ppodice": 3e-4}, "approx. KL"),
    ],
)
def test_plot_functions_draw_on_the_given_ax(draw):
    fig, ax = plt.subplots()
    try:
        assert draw(ax) is ax
        assert ax.lines or ax.images or ax.collections
    finally:
        plt.close(fig)


def test_learning_curve_band_is_mean_plus_minus_standard_error():
    fig, ax = plt.subplots()
    plots.plot_learning_curves(ax, {"a": CURVES["ppo"]}, n_points=3)
    np.testing.assert_allclose(ax.lines[0].get_ydata(), [1.5, 2.0, 3.5])
    plt.close(fig)


def test_markdown_table():
    text = markdown_table(pd.DataFrame({"algo": ["ppo"], "value": [np.nan], "big": [12345.678]}))
    assert text.splitlines()[2] == "| ppo | n/a | 12,345.7 |"
