"""The step-size study's tables from a sweep folder: outcome per run, summary per step size, cliffs, entropy per update."""

from __future__ import annotations

import dataclasses
import importlib.util
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

__all__ = ["StudyTables", "collect_study", "find_cliffs", "outcomes", "save_study_tables", "summarise"]


def _truthy(value: Any) -> bool:
    """True / 1 (JSON booleans, or numbers after a CSV round trip); anything else (NaN, None): False."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    return isinstance(value, (int, float, np.number)) and float(value) == 1.0


def outcomes(frame: pd.DataFrame) -> pd.DataFrame:
    """
    Success or censoring per run: a finished run (``status == "ok"``) that reached the threshold succeeds at the
    iteration / env step the rule was met, else is censored at what it ran (a lower bound); others: neither, NaN.

    :param frame: One row per run with ``status``, ``reached``, ``threshold_iteration``, ``threshold_timestep``,
        ``iterations``, ``timesteps``
    :return: A copy with ``success``, ``censored``, ``iterations_to_threshold`` and ``steps_to_threshold``
    """
    out = frame.copy()
    ok = out["status"].eq("ok").to_numpy()
    reached = np.array([_truthy(value) for value in out["reached"]], dtype=bool) & ok
    censored = ok & ~reached
    for target, observed, cap in (
        ("iterations_to_threshold", "threshold_iteration", "iterations"),
        ("steps_to_threshold", "threshold_timestep", "timesteps"),
    ):
        hit = pd.to_numeric(out[observed], errors="coerce").to_numpy(dtype=float)
        ran = pd.to_numeric(out[cap], errors="coerce").to_numpy(dtype=float)
        out[target] = np.where(reached, hit, np.where(censored, ran, np.nan))
    # reached: one dtype (bool) for Parquet, False for runs that did not finish
    return out.assign(reached=reached, success=reached, censored=censored)


_CELL = ["algo", "optimizer", "parameterisation", "env_id"]


def summarise(frame: pd.DataFrame) -> pd.DataFrame:
    """
    One row per algorithm x optimiser x parameterisation x step size: the seeds that reached the threshold, the
    median iterations / steps to threshold (censored runs count as infinite), the mean final return and entropy.

    :param frame: From :func:`outcomes`
    :return: The summary, sorted by cell and step size
    """
    rows = []
    for keys, group in frame.groupby([*_CELL, "learning_rate"], sort=True):
        finished = group[group["success"] | group["censored"]]
        row: dict[str, Any] = dict(zip([*_CELL, "learning_rate"], keys))
        row.update(n_runs=len(group), n_ok=len(finished), n_success=int(group["success"].sum()))
        row["success_rate"] = row["n_success"] / len(finished) if len(finished) else float("nan")
        for column, name in (("iterations_to_threshold", "median_iterations"), ("steps_to_threshold", "median_steps")):
            values = np.where(finished["success"], finished[column].to_numpy(dtype=float), np.inf)
            row[name] = float(np.median(values)) if len(values) else float("nan")
        for column in ("final_return", "final_entropy_normalized"):
            values = pd.to_numeric(finished.get(column, pd.Series(dtype=float)), errors="coerce").to_numpy(dtype=float)
            row[f"mean_{column}"] = float(np.nanmean(values)) if np.isfinite(values).any() else float("nan")
        rows.append(row)
    columns = [*_CELL, "learning_rate", "n_runs", "n_ok", "n_success", "success_rate", "median_iterations", "median_steps"]
    return pd.DataFrame(rows, columns=[*columns, "mean_final_return", "mean_final_entropy_normalized"])


def find_cliffs(summary: pd.DataFrame) -> pd.DataFrame:
    """
    Per algorithm x optimiser x parameterisation: the fastest step size (smallest median iterations to threshold)
    and the cliff, the first larger step size at which fewer than half of the finished seeds reach the threshold.

    :param summary: From :func:`summarise`
    :return: One row per cell: ``best_learning_rate``, ``best_median_iterations``, ``cliff_learning_rate`` (NaN when
        there is none in the range, or nothing reached the threshold) and the cliff's mean final return / entropy
    """
    rows = []
    for keys, group in summary.groupby(_CELL, sort=True):
        group = group.sort_values("learning_rate")
        finite = group[np.isfinite(group["median_iterations"])]
        best = cliff = None
        if len(finite):
            best = finite.loc[finite["median_iterations"].idxmin()]
            above = group[(group["learning_rate"] > best["learning_rate"]) & (group["success_rate"] < 0.5)]
            cliff = above.iloc[0] if len(above) else None
        row: dict[str, Any] = dict(zip(_CELL, keys))
        for prefix, chosen, columns in (
            ("best", best, ["learning_rate", "median_iterations", "mean_final_entropy_normalized"]),
            ("cliff", cliff, ["learning_rate", "success_rate", "mean_final_return", "mean_final_entropy_normalized"]),
        ):
            row.update({f"{prefix}_{column}": np.nan if chosen is None else chosen[column] for column in columns})
        rows.append(row)
    return pd.DataFrame(rows)


@dataclass
class StudyTables:
    """
    :param runs: One row per run (outcome columns from :func:`outcomes`)
    :param entropy: Long format: ``run_id, algo, optimizer, parameterisation, learning_rate, seed, iteration,
        timesteps, entropy, entropy_normalized`` (discretised entropy after each update)
    :param summary: From :func:`summarise`
    :param cliffs: From :func:`find_cliffs`
    """

    runs: pd.DataFrame
    entropy: pd.DataFrame
    summary: pd.DataFrame
    cliffs: pd.DataFrame


_RUN_KEYS = ["run_id", "algo", "optimizer", "parameterisation", "learning_rate", "seed"]
_TRACE = ["iteration", "timesteps", "entropy", "entropy_normalized"]


def _read_entropy(path: Path, finished: bool) -> pd.DataFrame:
    """The discretised entropy per update from a run's ``diagnostics.csv`` (empty for an unfinished run)."""
    if not finished or not path.is_file() or path.stat().st_size == 0:
        return pd.DataFrame(columns=_TRACE)
    frame = pd.read_csv(path)  # its "entropy" is the differential one: the study's is the discretised one
    return frame[["iteration", "timesteps"]].assign(
        entropy=frame.get("discretized_entropy", np.nan),
        entropy_normalized=frame.get("discretized_entropy_normalized", np.nan),
    )


def collect_study(out_dir: str | Path, tables: Any = None) -> StudyTables:
    """
    The study's tables from a sweep folder (rebuilt from the run folders alone).

    :param out_dir: The sweep folder of a ``stepsize_study``
    :param tables: Its :class:`~sb3_ppodice.experiments.collect.Tables` if already collected
    :return: :class:`StudyTables`
    """
    from sb3_ppodice.experiments.collect import collect
    from sb3_ppodice.experiments.layout import RESULT_NAME, load_plan, read_json

    out_dir = Path(out_dir)
    tables = tables if tables is not None else collect(out_dir)
    plan, _ = load_plan(out_dir)
    status = dict(zip(tables.runs["run_id"], tables.runs["status"])) if len(tables.runs) else {}
    curves = tables.curves
    train = curves[curves["source"] == "train"] if len(curves) else curves
    rows: list[dict[str, Any]] = []
    traces: list[pd.DataFrame] = []
    for run in plan:
        stopping = dict(run.stopping)
        result = read_json(out_dir / run.run_id / RESULT_NAME) or {}
        observed = dict(result.get("stopping") or {})
        row: dict[str, Any] = {
            "run_id": run.run_id,
            "algo": run.algo,
            "env_id": run.env_id,
            "optimizer": run.point.get("optimizer"),
            "parameterisation": run.point.get("parameterisation"),
            "learning_rate": float(run.point.get("learning_rate", np.nan)),
            "seed": run.seed,
            "status": status.get(run.run_id, "missing"),
            "threshold": stopping.get("threshold", np.nan),
            "n_episodes": stopping.get("n_episodes", np.nan),
            "max_iterations": stopping.get("max_iterations") or np.nan,
            "n_timesteps": run.n_timesteps,
        }
        for key in ("reached", "threshold_iteration", "threshold_timestep", "iterations", "timesteps", "lower_bound"):
            value = observed.get(key)
            row[key] = np.nan if value is None else value
        mine = train[train["run_id"] == run.run_id] if len(train) else train
        returns = mine.sort_values("timestep")["value"].to_numpy(float) if len(mine) else np.zeros(0)
        window = int(stopping.get("n_episodes") or 20)
        row["n_train_episodes"] = len(returns)
        row["final_return"] = float(np.mean(returns[-window:])) if len(returns) else np.nan
        entropy = _read_entropy(out_dir / run.run_id / "diagnostics.csv", row["status"] == "ok")
        row["final_entropy"] = float(entropy["entropy"].iloc[-1]) if len(entropy) else np.nan
        row["final_entropy_normalized"] = float(entropy["entropy_normalized"].iloc[-1]) if len(entropy) else np.nan
        row["wall_time_s"] = float(result.get("wall_time_s", np.nan))
        rows.append(row)
        if len(entropy):
            traces.append(entropy.assign(**{key: row[key] for key in _RUN_KEYS}))
    runs = outcomes(pd.DataFrame(rows)) if rows else pd.DataFrame()
    columns = [*_RUN_KEYS, *_TRACE]
    entropy_frame = pd.concat(traces, ignore_index=True)[columns] if traces else pd.DataFrame(columns=columns)
    summary = summarise(runs) if len(runs) else pd.DataFrame()
    cliffs = find_cliffs(summary) if len(summary) else pd.DataFrame()
    return StudyTables(runs, entropy_frame, summary, cliffs)


def save_study_tables(study: StudyTables, folder: str | Path) -> dict[str, Path]:
    """
    :param study: From :func:`collect_study`
    :param folder: Destination (created), e.g. ``<sweep>/tables``
    :return: Table name -> file (Parquet, or CSV without pyarrow)
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    parquet = importlib.util.find_spec("pyarrow") is not None
    written = {}
    for name, frame in ((item.name, getattr(study, item.name)) for item in dataclasses.fields(study)):
        path = folder / f"study_{name}.{'parquet' if parquet else 'csv'}"
        (frame.to_parquet if parquet else frame.to_csv)(path, index=False)
        written[f"study_{name}"] = path
    return written
