"""
The sweep report's figures, drawn by :mod:`sb3_ppodice.experiments.plots` into the report's ``figures/`` folder: one
colour per algorithm and one line style per configuration in every figure.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sb3_ppodice.experiments import analysis, plots, stats
from sb3_ppodice.experiments.collect import Tables
from sb3_ppodice.experiments.document import Document

__all__ = ["draw_figures", "slug"]

# (keys in order of preference, name): the diagnostics callback's exact values first, else SB3's train/* values.
_DIAGNOSTICS = (
    (("diag/entropy", "train/entropy_loss"), "entropy (callback) / entropy loss (SB3)"),
    (("diag/kl_mean", "train/approx_kl"), "KL(old || new) (callback) / approx. KL (SB3)"),
    (("diag/clip_fraction", "train/clip_fraction"), "clip fraction"),
)
# PPODICE's own panel: (key, y label, symmetric log scale)
_PPODICE_DIAGNOSTICS = (
    ("train/divergence", "divergence after the update", True),
    ("train/divergence_heldout", "held-out divergence (truth 0)", True),
    ("train/dice_lambda", "lambda", False),
    ("diag/discretized_entropy", "discretised entropy", False),
    ("train/disc_active_fraction", "discriminator units active", False),
)


def _by_run(frame: pd.DataFrame) -> list[tuple[np.ndarray, np.ndarray]]:
    return [(g["timestep"].to_numpy(float), g["value"].to_numpy(float)) for _, g in frame.groupby("run_id", sort=True)]


def _label(algo: str, config: str) -> str:
    return f"{algo} ({config})" if config and config != "defaults" else algo


class _Figures:
    """Draws the report's figures into ``folder`` and adds them to the document."""

    def __init__(self, tables: Tables, groups: pd.DataFrame, best: pd.DataFrame, doc: Document, folder: Path):
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        self.plt = plt
        self.tables, self.runs, self.groups, self.best, self.doc, self.folder = tables, tables.runs, groups, best, doc, folder
        self.written: list[Path] = []
        self.envs = sorted(best["env_id"].unique()) if len(best) else []
        self.best_hash = {(row.env_id, row.algo): row.config_hash for row in best.itertuples()}
        self.configs = {(row.algo, row.env_id, row.config_hash): row.config for row in groups.itertuples()}
        folder.mkdir(parents=True, exist_ok=True)

    def save(self, fig: Any, name: str, caption: str) -> None:
        path = self.folder / f"{name}.png"
        fig.tight_layout()
        fig.savefig(path, dpi=90)
        self.plt.close(fig)
        self.written.append(path)
        self.doc.figure(path, caption)

    def final_evals(self, env_id: str, algo: str, config_hash: str) -> np.ndarray:
        return analysis.run_values(self.runs, algo, env_id, config_hash, "final_eval_return")

    def styles(self, env_id: str) -> dict[str, tuple[Any, str]]:
        """One colour per algorithm, one line style per configuration of it (the same in every figure)."""
        chosen = self.groups[self.groups["env_id"] == env_id].sort_values(["algo", "config_hash"])
        labels = [_label(row.algo, row.config) for row in chosen.itertuples()]
        return plots.label_colors(labels, dict(zip(labels, chosen["algo"])))

    def curves(self, source: str, env_id: str, algo: str, config_hash: str) -> list[tuple[np.ndarray, np.ndarray]]:
        runs, frame = self.runs, self.tables.curves
        chosen = runs[(runs["env_id"] == env_id) & (runs["algo"] == algo) & (runs["config_hash"] == config_hash)]
        ids = set(chosen.loc[chosen["status"] == "ok", "run_id"])
        return _by_run(frame[(frame["source"] == source) & frame["run_id"].isin(ids)] if len(frame) else frame)

    def series(self, part: pd.DataFrame, env_id: str, key: str) -> dict[str, list[tuple[np.ndarray, np.ndarray]]]:
        series = {}
        for (algo, config_hash), group in part[part["key"] == key].groupby(["algo", "config_hash"], sort=True):
            config = self.configs.get((algo, env_id, config_hash))
            label = _label(algo, config) if config is not None else f"{algo} {config_hash}"
            series[label] = _by_run(group)
        return series

    def learning_curves(self) -> None:
        self.doc.heading("Learning curves")
        for env_id in self.envs:
            chosen = self.best[self.best["env_id"] == env_id]
            fig, axes = self.plt.subplots(1, 2, figsize=(11, 3.8))
            for ax, source, title in zip(axes, ("train", "eval"), ("training episodes (Monitor)", "deterministic evaluation")):
                curves = {
                    _label(r.algo, r.config): self.curves(source, env_id, r.algo, r.config_hash) for r in chosen.itertuples()
                }
                plots.plot_learning_curves(ax, curves, title=f"{env_id}: {title}", styles=self.styles(env_id))
            caption = f"{env_id}: best configuration per algorithm, mean +- standard error across seeds"
            self.save(fig, f"curves_{slug(env_id)}", caption)

    def heatmaps(self) -> None:
        self.doc.heading("Hyperparameter heatmaps (mean final evaluation return)")
        n_before = len(self.written)
        for (algo, env_id), part in self.groups.groupby(["algo", "env_id"], sort=True):
            keys = [column for column in part.columns if column.startswith("hp.") and part[column].notna().any()]
            numeric = [key for key in keys if pd.to_numeric(part[key], errors="coerce").notna().any()]
            if not numeric or len(part) < 2:
                continue
            row_key = "hp.learning_rate" if "hp.learning_rate" in numeric else numeric[0]
            others = [key for key in numeric if key != row_key]
            col_key = "hp.batch_size" if "hp.batch_size" in others else next(iter(others), None)
            row_values = sorted(part[row_key].dropna().unique())
            col_values = sorted(part[col_key].dropna().unique()) if col_key else ["-"]
            cells = np.full((len(row_values), len(col_values)), np.nan)
            for row, col, value in zip(part[row_key], part[col_key] if col_key else ["-"] * len(part), part["eval_mean"]):
                if row in row_values and col in col_values:
                    cells[row_values.index(row), col_values.index(col)] = value
            fig, ax = self.plt.subplots(figsize=(1.6 + 1.3 * len(col_values), 1.2 + 0.7 * len(row_values)))
            col_name = col_key[3:] if col_key else ""
            plots.plot_heatmap(ax, cells, row_values, col_values, row_key[3:], col_name, title=f"{algo} on {env_id}")
            caption = f"{algo} on {env_id}: mean final evaluation return per configuration"
            self.save(fig, f"heatmap_{slug(algo)}_{slug(env_id)}", caption)
        if len(self.written) == n_before:
            self.doc.text("_(no algorithm has a grid of two or more configurations: no heatmap)_")

    def boxplots(self) -> None:
        self.doc.heading("Final reward per configuration")
        for env_id in self.envs:
            part = self.groups[self.groups["env_id"] == env_id]
            values = {
                f"{row.algo}\n{row.config}": self.final_evals(env_id, row.algo, row.config_hash) for row in part.itertuples()
            }
            fig, ax = self.plt.subplots(figsize=(max(5.0, 1.1 * len(values)), 4))
            plots.plot_boxplot(ax, values, title=f"{env_id}: final deterministic evaluation return")
            caption = f"{env_id}: final evaluation return per configuration (one dot per seed)"
            self.save(fig, f"boxplot_{slug(env_id)}", caption)

    def intervals(self, comparisons: pd.DataFrame, seed: int, n_resamples: int) -> None:
        self.doc.heading("Interval estimates")
        for env_id in self.envs:
            chosen = self.best[self.best["env_id"] == env_id]
            estimates = {row.algo: (row.eval_iqm, (row.eval_iqm_low, row.eval_iqm_high)) for row in chosen.itertuples()}
            improvement = {}
            for row in comparisons[comparisons["env_id"] == env_id].itertuples() if len(comparisons) else []:
                a, b = (self.final_evals(env_id, algo, self.best_hash[env_id, algo]) for algo in (row.algo, row.baseline))
                rng = analysis.group_rng(seed, "poi", env_id, row.algo)
                improvement[f"{row.algo} > {row.baseline}"] = stats.probability_of_improvement_ci(a, b, n_resamples, rng=rng)
            fig, axes = self.plt.subplots(1, 2, figsize=(11, 1.5 + 0.5 * max(len(estimates), len(improvement), 1)))
            plots.plot_intervals(axes[0], estimates, xlabel="IQM of final evaluation return (95 % bootstrap CI)", title=env_id)
            plots.plot_probability_of_improvement(axes[1], improvement, title=f"{env_id}: probability of improvement")
            caption = f"{env_id}: IQM with 95 % CI (best configurations) and probability of improvement"
            self.save(fig, f"intervals_{slug(env_id)}", caption)

    def diagnostics(self) -> None:
        diagnostics = self.tables.diagnostics
        if not len(diagnostics):
            return
        self.doc.heading("Diagnostics over time")
        for env_id in self.envs:
            part = diagnostics[diagnostics["env_id"] == env_id]
            present = set(part["key"])
            policy = [
                (next(k for k in keys if k in present), name, False) for keys, name in _DIAGNOSTICS if present & set(keys)
            ]
            dice = [entry for entry in _PPODICE_DIAGNOSTICS if entry[0] in present]
            styles = self.styles(env_id)
            for panel, name, caption in (
                (policy, "diagnostics", "policy diagnostics per update (thin: runs, bold: median)"),
                (dice, "ppodice", "PPODICE's discriminator per update (thin: runs, bold: median)"),
            ):
                if not panel:
                    continue
                fig, axes = self.plt.subplots(1, len(panel), figsize=(3.3 * len(panel), 3.0), squeeze=False)
                for ax, (key, label, symlog) in zip(axes[0], panel):
                    plots.plot_diagnostic(ax, self.series(part, env_id, key), styles, label, symlog=symlog)
                    ax.set_title(key, fontsize="x-small")
                self.save(fig, f"{name}_{slug(env_id)}", f"{env_id}: {caption}")


def draw_figures(
    tables: Tables,
    groups: pd.DataFrame,
    best: pd.DataFrame,
    comparisons: pd.DataFrame,
    doc: Document,
    folder: Path,
    seed: int,
    n_resamples: int,
) -> list[Path]:
    """
    Draw the report's figures (curves, heatmaps, box plots, intervals, diagnostics) into ``folder`` and ``doc``.

    :return: The PNG files
    """
    figures = _Figures(tables, groups, best, doc, folder)
    figures.learning_curves()
    figures.heatmaps()
    figures.boxplots()
    figures.intervals(comparisons, seed, n_resamples)
    figures.diagnostics()
    return figures.written


def slug(text: str) -> str:
    """:return: ``text`` as a file name (letters, digits, '-' and '_')"""
    return "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in text)
