"""
The sweep report: ``report.md`` and a self-contained ``report.html`` (figures embedded) in the sweep folder,
with the tables (per-configuration results, best configuration per algorithm/env, reliability ranking,
significance tests) and the figures, answering which algorithm converges most reliably, fastest, and with the
best final reward. Rebuildable at any time: everything is recomputed from the run folders.
"""

from __future__ import annotations

import base64
import html
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sb3_ppodice.experiments import analysis, kinds, plots, stats
from sb3_ppodice.experiments.collect import Tables, collect, save_tables

__all__ = ["Document", "ReportFiles", "build_report", "markdown_table"]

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


@dataclass
class ReportFiles:
    """
    :param markdown: ``report.md``
    :param html: ``report.html``
    :param figures: The PNG files
    :param tables: Table name -> file
    :param n_runs: Runs in the plan (each counted once)
    :param status: Status -> count
    """

    markdown: Path
    html: Path
    figures: list[Path]
    tables: dict[str, Path]
    n_runs: int
    status: dict[str, int]


def _cell(value: Any) -> str:
    if isinstance(value, (float, np.floating)):
        number = float(value)
        if not math.isfinite(number):
            return "n/a" if math.isnan(number) else str(number)
        return f"{number:,.1f}" if abs(number) >= 1000 else f"{number:.4g}"
    return str(value).replace("|", "\\|").replace("\n", " ")


#: Readable table headers for the harness's column names (others: underscores become spaces)
HEADERS = {
    "env_id": "env",
    "algo": "algorithm",
    "config_hash": "config hash",
    "n_ok": "runs ok",
    "n_runs": "runs",
    "n_failed": "runs failed",
    "eval_mean": "final eval: mean",
    "eval_std": "std",
    "eval_sem": "s.e.",
    "eval_cv": "CV",
    "eval_cv_flag": "CV unreliable",
    "eval_iqm": "IQM",
    "eval_iqm_low": "IQM 95% low",
    "eval_iqm_high": "IQM 95% high",
    "train_mean": "final train reward: mean",
    "train_iqm": "train IQM",
    "t80_median": "T80 (median)",
    "threshold_reached": "runs reaching threshold",
    "time_to_threshold_median": "time to threshold (median)",
    "difference": "IQM difference",
    "difference_low": "diff. 95% low",
    "difference_high": "diff. 95% high",
    "cohens_d": "Cohen's d",
    "hedges_g": "Hedges' g",
    "probability_of_improvement": "P(improvement)",
    "mann_whitney_u": "Mann-Whitney U",
    "mann_whitney_p": "MW p",
    "mann_whitney_p_holm": "MW p (Holm)",
    "welch_t": "Welch t",
    "welch_p": "Welch p",
    "welch_p_holm": "Welch p (Holm)",
    "n_a": "n",
    "n_b": "n baseline",
    "smallest_possible_p": "smallest possible p",
    "smoothness_std_mean": "smoothness (std)",
    "smoothness_detrended_mean": "smoothness (detrended)",
    "wall_time_s_mean": "wall time (s)",
    "run_id": "run",
}


def header(column: str) -> str:
    """:return: The readable header of a table column (``hp.<key>`` stays the hyperparameter's name)"""
    if column.startswith("hp."):
        return column[3:]
    return HEADERS.get(column, column.replace("_", " "))


def _inline_html(text: str) -> str:
    """Escape, then render the markdown the report's texts use: ``**bold**``, ``_italic_`` and ```code```."""
    text = html.escape(text)
    text = re.sub(r"\*\*(.+?)\*\*", r"<b>\1</b>", text)
    text = re.sub(r"`([^`]+)`", r"<code>\1</code>", text)
    return re.sub(r"(?<![\w/])_(?=\S)(.+?)(?<=\S)_(?![\w/])", r"<i>\1</i>", text)


def markdown_table(frame: pd.DataFrame, columns: list[str] | None = None) -> str:
    """
    :param frame: A table
    :param columns: Columns to show (default all)
    :return: A GitHub-flavoured markdown table (floats to 4 significant digits, NaN as n/a)
    """
    columns = [column for column in (columns or list(frame.columns)) if column in frame.columns]
    if frame.empty or not columns:
        return "_(none)_"
    lines = ["| " + " | ".join(header(column) for column in columns) + " |", "|" + "---|" * len(columns)]
    for _, row in frame[columns].iterrows():
        lines.append("| " + " | ".join(_cell(row[column]) for column in columns) + " |")
    return "\n".join(lines)


class Document:
    """Blocks rendered both to markdown and to self-contained HTML."""

    def __init__(self) -> None:
        self.blocks: list[tuple[str, Any]] = []

    def heading(self, text: str, level: int = 2) -> None:
        self.blocks.append(("heading", (level, text)))

    def text(self, text: str) -> None:
        self.blocks.append(("text", text))

    def table(self, frame: pd.DataFrame, columns: list[str] | None = None) -> None:
        self.blocks.append(("table", (frame, columns)))

    def figure(self, path: Path, caption: str) -> None:
        self.blocks.append(("figure", (path, caption)))

    def markdown(self, root: Path) -> str:
        out = []
        for kind, payload in self.blocks:
            if kind == "heading":
                out.append("#" * payload[0] + " " + payload[1])
            elif kind == "text":
                out.append(payload)
            elif kind == "table":
                out.append(markdown_table(*payload))
            else:
                path, caption = payload
                out.append(f"![{caption}]({path.relative_to(root).as_posix()})\n\n_{caption}_")
        return "\n\n".join(out) + "\n"

    def html(self, title: str) -> str:
        body = []
        for kind, payload in self.blocks:
            if kind == "heading":
                body.append(f"<h{payload[0]}>{_inline_html(payload[1])}</h{payload[0]}>")
            elif kind == "text":
                body.append(f"<p>{_inline_html(payload)}</p>")
            elif kind == "table":
                frame, columns = payload
                shown = frame[[c for c in (columns or list(frame.columns)) if c in frame.columns]] if len(frame) else frame
                shown = shown.rename(columns=header)
                body.append(
                    shown.to_html(index=False, na_rep="n/a", float_format=_cell, border=0)
                    if len(frame)
                    else "<p><i>(none)</i></p>"
                )
            else:
                path, caption = payload
                data = base64.b64encode(path.read_bytes()).decode()
                body.append(
                    f'<figure><img src="data:image/png;base64,{data}" alt="{html.escape(caption)}">'
                    f"<figcaption>{html.escape(caption)}</figcaption></figure>"
                )
        style = (
            "body{font-family:sans-serif;max-width:1100px;margin:auto}table{border-collapse:collapse;font-size:12px}"
            "td,th{padding:2px 6px;border-bottom:1px solid #ddd}img{max-width:100%}"
        )
        head = f"<head><meta charset='utf-8'><title>{html.escape(title)}</title><style>{style}</style></head>"
        return f"<!DOCTYPE html><html>{head}<body>{''.join(body)}</body></html>\n"


def _curves(
    frame: pd.DataFrame, runs: pd.DataFrame, source: str, env_id: str, algo: str, config_hash: str
) -> list[tuple[np.ndarray, np.ndarray]]:
    ids = runs[
        (runs["env_id"] == env_id) & (runs["algo"] == algo) & (runs["config_hash"] == config_hash) & (runs["status"] == "ok")
    ]["run_id"]
    part = frame[(frame["source"] == source) & frame["run_id"].isin(set(ids))] if len(frame) else frame
    return [
        (group["timestep"].to_numpy(float), group["value"].to_numpy(float)) for _, group in part.groupby("run_id", sort=True)
    ]


def _heatmap_axes(groups: pd.DataFrame) -> tuple[str, str | None] | None:
    keys = [column for column in groups.columns if column.startswith("hp.") and groups[column].notna().any()]
    numeric = [key for key in keys if pd.to_numeric(groups[key], errors="coerce").notna().any()]
    if not numeric:
        return None
    rows = "hp.learning_rate" if "hp.learning_rate" in numeric else numeric[0]
    cols = (
        "hp.batch_size"
        if "hp.batch_size" in numeric and rows != "hp.batch_size"
        else next((k for k in numeric if k != rows), None)
    )
    return rows, cols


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
        folder.mkdir(parents=True, exist_ok=True)

    def save(self, fig: Any, name: str, caption: str) -> None:
        path = self.folder / f"{name}.png"
        fig.tight_layout()
        fig.savefig(path, dpi=90)
        self.plt.close(fig)
        self.written.append(path)
        self.doc.figure(path, caption)

    def best_hash(self, env_id: str, algo: str) -> str:
        return str(self.best[(self.best.env_id == env_id) & (self.best.algo == algo)]["config_hash"].iloc[0])

    def learning_curves(self) -> None:
        self.doc.heading("Learning curves")
        for env_id in self.envs:
            chosen = self.best[self.best["env_id"] == env_id]
            fig, axes = self.plt.subplots(1, 2, figsize=(11, 3.8))
            for ax, source, title in zip(axes, ("train", "eval"), ("training episodes (Monitor)", "deterministic evaluation")):
                curves = {
                    self._label(row.algo, row.config): _curves(
                        self.tables.curves, self.runs, source, env_id, row.algo, row.config_hash
                    )
                    for row in chosen.itertuples()
                }
                plots.plot_learning_curves(ax, curves, title=f"{env_id}: {title}", styles=self._styles(env_id))
            caption = f"{env_id}: best configuration per algorithm, mean +- standard error across seeds"
            self.save(fig, f"curves_{_slug(env_id)}", caption)

    def heatmaps(self) -> None:
        self.doc.heading("Hyperparameter heatmaps (mean final evaluation return)")
        n_before = len(self.written)
        for (algo, env_id), part in self.groups.groupby(["algo", "env_id"], sort=True):
            axes_keys = _heatmap_axes(part)
            if axes_keys is None or len(part) < 2:
                continue
            row_key, col_key = axes_keys
            row_values = sorted(part[row_key].dropna().unique())
            col_values = sorted(part[col_key].dropna().unique()) if col_key else ["-"]
            cells = np.full((len(row_values), len(col_values)), np.nan)
            for _, group in part.iterrows():
                if group[row_key] in row_values and (col_key is None or group[col_key] in col_values):
                    cells[row_values.index(group[row_key]), col_values.index(group[col_key]) if col_key else 0] = group[
                        "eval_mean"
                    ]
            fig, ax = self.plt.subplots(figsize=(1.6 + 1.3 * len(col_values), 1.2 + 0.7 * len(row_values)))
            col_name = col_key[3:] if col_key else ""
            plots.plot_heatmap(ax, cells, row_values, col_values, row_key[3:], col_name, title=f"{algo} on {env_id}")
            caption = f"{algo} on {env_id}: mean final evaluation return per configuration"
            self.save(fig, f"heatmap_{_slug(algo)}_{_slug(env_id)}", caption)
        if len(self.written) == n_before:
            self.doc.text("_(no algorithm has a grid of two or more configurations: no heatmap)_")

    def boxplots(self) -> None:
        self.doc.heading("Final reward per configuration")
        for env_id in self.envs:
            part = self.groups[self.groups["env_id"] == env_id]
            values = {
                f"{row.algo}\n{row.config}": analysis.run_values(
                    self.runs, row.algo, env_id, row.config_hash, "final_eval_return"
                )
                for row in part.itertuples()
            }
            fig, ax = self.plt.subplots(figsize=(max(5.0, 1.1 * len(values)), 4))
            plots.plot_boxplot(ax, values, title=f"{env_id}: final deterministic evaluation return")
            self.save(
                fig, f"boxplot_{_slug(env_id)}", f"{env_id}: final evaluation return per configuration (one dot per seed)"
            )

    def intervals(self, comparisons: pd.DataFrame, seed: int, n_resamples: int) -> None:
        self.doc.heading("Interval estimates")
        for env_id in self.envs:
            chosen = self.best[self.best["env_id"] == env_id]
            estimates = {row.algo: (row.eval_iqm, (row.eval_iqm_low, row.eval_iqm_high)) for row in chosen.itertuples()}
            improvement = {}
            for row in comparisons[comparisons["env_id"] == env_id].itertuples() if len(comparisons) else []:
                a = analysis.run_values(self.runs, row.algo, env_id, self.best_hash(env_id, row.algo), "final_eval_return")
                b = analysis.run_values(
                    self.runs, row.baseline, env_id, self.best_hash(env_id, row.baseline), "final_eval_return"
                )
                rng = analysis.group_rng(seed, "poi", env_id, row.algo)
                improvement[f"{row.algo} > {row.baseline}"] = stats.probability_of_improvement_ci(a, b, n_resamples, rng=rng)
            fig, axes = self.plt.subplots(1, 2, figsize=(11, 1.5 + 0.5 * max(len(estimates), len(improvement), 1)))
            plots.plot_intervals(axes[0], estimates, xlabel="IQM of final evaluation return (95 % bootstrap CI)", title=env_id)
            plots.plot_probability_of_improvement(axes[1], improvement, title=f"{env_id}: probability of improvement")
            caption = f"{env_id}: IQM with 95 % CI (best configurations) and probability of improvement"
            self.save(fig, f"intervals_{_slug(env_id)}", caption)

    def _styles(self, env_id: str) -> dict[str, tuple[Any, str]]:
        """One colour per algorithm, one line style per configuration of it (the same in every figure)."""
        chosen = self.groups[self.groups["env_id"] == env_id].sort_values(["algo", "config_hash"])
        labels = [self._label(row.algo, row.config) for row in chosen.itertuples()]
        return plots.label_colors(labels, {self._label(r.algo, r.config): r.algo for r in chosen.itertuples()})

    @staticmethod
    def _label(algo: str, config: str) -> str:
        return f"{algo} ({config})" if config and config != "defaults" else algo

    def _series(self, part: pd.DataFrame, env_id: str, key: str) -> dict[str, list[tuple[np.ndarray, np.ndarray]]]:
        series: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
        for (algo, config_hash), group in part[part["key"] == key].groupby(["algo", "config_hash"], sort=True):
            info = self.groups[(self.groups.algo == algo) & (self.groups.env_id == env_id)]
            info = info[info.config_hash == config_hash]
            label = self._label(algo, info["config"].iloc[0]) if len(info) else f"{algo} {config_hash}"
            series[label] = [(g["timestep"].to_numpy(float), g["value"].to_numpy(float)) for _, g in group.groupby("run_id")]
        return series

    def diagnostics(self) -> None:
        diagnostics = self.tables.diagnostics
        if not len(diagnostics):
            return
        self.doc.heading("Diagnostics over time")
        for env_id in self.envs:
            part = diagnostics[diagnostics["env_id"] == env_id]
            present = set(part["key"])
            keys = [
                (next(k for k in options if k in present), name, False)
                for options, name in _DIAGNOSTICS
                if present & set(options)
            ]
            dice = [entry for entry in _PPODICE_DIAGNOSTICS if entry[0] in present]
            styles = self._styles(env_id)
            for panel, name, caption in (
                (keys, "diagnostics", "policy diagnostics per update (thin: runs, bold: median)"),
                (dice, "ppodice", "PPODICE's discriminator per update (thin: runs, bold: median)"),
            ):
                if not panel:
                    continue
                fig, axes = self.plt.subplots(1, len(panel), figsize=(3.3 * len(panel), 3.0), squeeze=False)
                for ax, (key, label, symlog) in zip(axes[0], panel):
                    plots.plot_diagnostic(ax, self._series(part, env_id, key), styles, label, symlog=symlog)
                    ax.set_title(key, fontsize="x-small")
                self.save(fig, f"{name}_{_slug(env_id)}", f"{env_id}: {caption}")


def _figures(
    tables: Tables,
    groups: pd.DataFrame,
    best: pd.DataFrame,
    comparisons: pd.DataFrame,
    doc: Document,
    folder: Path,
    seed: int,
    n_resamples: int,
) -> list[Path]:
    figures = _Figures(tables, groups, best, doc, folder)
    figures.learning_curves()
    figures.heatmaps()
    figures.boxplots()
    figures.intervals(comparisons, seed, n_resamples)
    figures.diagnostics()
    return figures.written


def _slug(text: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in text)


def build_report(out_dir: str | Path, n_resamples: int | None = None) -> ReportFiles:
    """
    Collect the sweep folder, save the tables (``tables/``), draw the figures (``figures/``), write
    ``report.md`` and ``report.html``.

    :param out_dir: The sweep folder
    :param n_resamples: Bootstrap resamples (default: the spec's ``bootstrap.n_resamples``)
    :return: :class:`ReportFiles`
    """
    out_dir = Path(out_dir)
    tables = collect(out_dir)
    table_files = save_tables(tables, out_dir / "tables")
    settings = tables.settings
    bootstrap = settings.get("bootstrap", {})
    n_resamples = int(n_resamples or bootstrap.get("n_resamples", 2000))
    seed = int(bootstrap.get("seed", 0))
    comparisons_settings = settings.get("comparisons", {})
    metric = comparisons_settings.get("metric", "final_eval_return")
    runs = tables.runs
    baseline = comparisons_settings.get("baseline") or (
        "ppodice" if (runs["algo"] == "ppodice").any() else str(runs["algo"].iloc[0])
    )

    groups = analysis.group_table(runs, n_resamples, seed)
    best = analysis.best_configs(groups, metric)
    comparisons = analysis.comparison_table(runs, best, baseline, metric, n_resamples, seed)
    ranking = analysis.reliability_ranking(groups, best)
    aggregate = analysis.normalized_aggregate(runs, best, n_resamples, seed)
    status = {name: int((runs["status"] == name).sum()) for name in ("ok", "failed", "unfinished", "missing")}

    name = settings.get("name", out_dir.name)
    doc = Document()
    doc.heading(f"Sweep report: {name}", 1)
    doc.text(
        f"{len(runs)} planned runs (each counted once): {status['ok']} ok, {status['failed']} failed, "
        f"{status['unfinished']} unfinished, {status['missing']} not started. Metrics are defined in docs/experiments.md; "
        f"intervals are percentile bootstrap 95 % CIs ({n_resamples} resamples, seed {seed}); tables are in tables/ "
        f"({', '.join(sorted({path.suffix for path in table_files.values()}))})."
    )
    study_figures: list[Path] = []
    plugin = kinds.study(settings.get("kind"))
    is_study = plugin is not None
    if plugin is not None:  # the study's section first; its many configurations get no generic per-configuration figures
        study_figures, study_files = plugin.add_report_section(doc, tables, out_dir)
        table_files.update(study_files)
    doc.heading("Answers")
    for line in analysis.answers(ranking, comparisons) if len(ranking) else ["No finished runs yet."]:
        doc.text(line)
    doc.text(
        "Caveat: each algorithm's best configuration is selected on the same seeds it is then compared on, which favours "
        "larger grids; confirm a claim on fresh seeds before relying on it."
    )
    if status["failed"] or status["unfinished"] or status["missing"]:
        doc.heading("Runs not finished")
        doc.table(runs[runs["status"] != "ok"], ["run_id", "status", "error"])
    doc.heading("Best configuration per algorithm and env")
    doc.table(
        best,
        [
            "env_id",
            "algo",
            "config",
            "n_ok",
            "eval_mean",
            "eval_std",
            "eval_cv",
            "eval_cv_flag",
            "eval_iqm",
            "eval_iqm_low",
            "eval_iqm_high",
            "train_mean",
            "t80_median",
            "threshold_reached",
            "time_to_threshold_median",
        ],
    )
    doc.heading("Reliability ranking")
    doc.table(ranking)
    doc.heading(
        f"Significance tests (pre-declared family: each algorithm's best configuration vs {baseline}'s, per env; "
        "Holm within the family)"
    )
    doc.table(
        comparisons,
        [
            "env_id",
            "algo",
            "baseline",
            "difference",
            "difference_low",
            "difference_high",
            "cohens_d",
            "hedges_g",
            "probability_of_improvement",
            "mann_whitney_u",
            "mann_whitney_p",
            "mann_whitney_p_holm",
            "welch_t",
            "welch_p",
            "welch_p_holm",
            "n_a",
            "n_b",
            "smallest_possible_p",
        ],
    )
    if len(aggregate):
        doc.heading("Normalised scores across envs (IQM, stratified bootstrap over envs)")
        doc.table(aggregate)
    doc.heading("Per-configuration results")
    hp_columns = [column for column in groups.columns if column.startswith("hp.")]
    doc.table(
        groups,
        [
            "env_id",
            "algo",
            "config_hash",
            *hp_columns,
            "n_runs",
            "n_ok",
            "n_failed",
            "eval_mean",
            "eval_std",
            "eval_cv",
            "eval_cv_flag",
            "eval_iqm",
            "eval_iqm_low",
            "eval_iqm_high",
            "train_mean",
            "train_std",
            "t80_median",
            "threshold",
            "threshold_reached",
            "time_to_threshold_median",
            "smoothness_std_mean",
            "smoothness_detrended_mean",
            "auc_train_mean",
            "normalized_final_eval_mean",
            "wall_time_s_mean",
        ],
    )
    figures = (
        _figures(tables, groups, best, comparisons, doc, out_dir / "figures", seed, n_resamples)
        if len(best) and not is_study
        else []
    )
    figures += study_figures

    markdown_path = out_dir / "report.md"
    html_path = out_dir / "report.html"
    markdown_path.write_text(doc.markdown(out_dir))
    html_path.write_text(doc.html(f"Sweep report: {name}"))
    return ReportFiles(markdown_path, html_path, figures, table_files, len(runs), status)
