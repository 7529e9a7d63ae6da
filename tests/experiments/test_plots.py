"""Plot functions take an ax, draw on it and return it; the markdown table renders NaN and floats."""

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest

from sb3_ppodice.experiments import plots
from sb3_ppodice.experiments.document import markdown_table

CURVES = {"ppo": [([0, 10, 20], [1.0, 2.0, 3.0]), ([0, 10, 20], [2.0, 2.0, 4.0])], "ppodice": [([0, 20], [0.0, 5.0])]}


@pytest.mark.parametrize(
    "draw",
    [
        lambda ax: plots.plot_learning_curves(ax, CURVES),
        lambda ax: plots.plot_heatmap(ax, [[1.0, np.nan], [3.0, 4.0]], [1e-4, 3e-4], [64, 256], "learning_rate", "batch_size"),
        lambda ax: plots.plot_boxplot(ax, {"ppo": [1.0, 2.0, 3.0], "ppodice": [2.0, 2.5]}),
        lambda ax: plots.plot_intervals(ax, {"ppo": (1.0, (0.5, 1.5)), "ppodice": (2.0, (1.0, 3.0))}),
        lambda ax: plots.plot_probability_of_improvement(ax, {"ppo > ppodice": (0.3, (0.1, 0.6))}),
        lambda ax: plots.plot_diagnostic(ax, CURVES, plots.label_colors(list(CURVES)), "approx. KL"),
        lambda ax: plots.plot_diagnostic(ax, CURVES, plots.label_colors(list(CURVES)), "divergence", symlog=True),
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
    header, rule, row = text.splitlines()
    cells = [[cell.strip() for cell in line.strip("|").split("|")] for line in (header, row)]
    assert cells == [["algorithm", "value", "big"], ["ppo", "n/a", "12,345.7"]]
    assert set(rule) == {"|", "-"}


def test_label_colors_tell_algorithms_and_configurations_apart():
    labels = ["ppo", "ppodice (lr=1)", "ppodice (lr=2)", "td3"]
    styles = plots.label_colors(labels, {"ppo": "ppo", "ppodice (lr=1)": "ppodice", "ppodice (lr=2)": "ppodice", "td3": "td3"})
    assert len(set(styles.values())) == 4  # every line distinguishable
    assert styles["ppodice (lr=1)"][0] == styles["ppodice (lr=2)"][0]  # one colour per algorithm
    assert len({styles[label][0] for label in ("ppo", "ppodice (lr=1)", "td3")}) == 3
    assert styles["ppodice (lr=1)"][1] != styles["ppodice (lr=2)"][1]


def test_diagnostic_lines_take_the_algorithm_colour_and_ticks_are_compact():
    fig, ax = plt.subplots()
    try:
        styles = plots.label_colors(list(CURVES))
        plots.plot_diagnostic(ax, {"ppo": [([0, 500_000, 1_000_000], [1.0, 2.0, 3.0])]}, styles, "kl")
        assert ax.lines and all(matplotlib.colors.same_color(line.get_color(), styles["ppo"][0]) for line in ax.lines)
        fig.canvas.draw()
        ticks = [t.get_text() for t in ax.get_xticklabels() if t.get_text()]
        assert "1M" in ticks and all(len(t) <= 5 for t in ticks), ticks
    finally:
        plt.close(fig)


def test_report_html_renders_the_markdown_of_its_texts_and_readable_headers():
    from sb3_ppodice.experiments.document import header, inline_html

    assert inline_html("_(none)_ and **p < 0.05** in `runs/quick`") == (
        "<i>(none)</i> and <b>p &lt; 0.05</b> in <code>runs/quick</code>"
    )
    assert inline_html("run_id and hp.learning_rate stay") == "run_id and hp.learning_rate stay"
    assert header("mann_whitney_p_holm") == "MW p (Holm)" and header("hp.batch_size") == "batch_size"
    assert header("some_new_column") == "some new column"
