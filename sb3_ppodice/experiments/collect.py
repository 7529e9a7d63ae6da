"""
Run folders -> tidy pandas tables, rebuilt from the folders alone and saved under ``<sweep>/tables/`` (Parquet, or
CSV without pyarrow): ``runs`` (one row per planned run, each counted once), ``curves`` (long format, ``source`` is
``train`` or ``eval``) and ``diagnostics`` (long format: SB3's ``train/*`` values and the diagnostics CSV's).
"""

from __future__ import annotations

import importlib.util
import json
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sb3_ppodice.experiments import metrics
from sb3_ppodice.experiments.layout import RESULT_NAME, load_plan, read_json

__all__ = ["Tables", "collect", "load_plan", "read_eval_curve", "read_monitor_curve", "run_metrics", "save_tables"]

_DIAGNOSTIC_KEYS = (
    "train/entropy_loss",
    "train/approx_kl",
    "train/clip_fraction",
    "train/std",
    "train/loss",
    # PPODICE's own
    "train/divergence",
    "train/divergence_heldout",
    "train/disc_active_fraction",
    "train/dice_lambda",
    "train/disc_recycled",
)
_NOT_DIAGNOSTICS = ("iteration", "n_updates")
#: The statuses a run's result.json may hold (anything else marks the run damaged)
RESULT_STATUSES = ("ok", "failed")
_TIMESTEP_COLUMNS = ("time/total_timesteps", "timesteps", "timestep", "num_timesteps", "total_timesteps")
_IDENT = ("run_id", "algo", "env_id", "seed", "config_hash")


@dataclass
class Tables:
    """
    :param runs: One row per run
    :param curves: Long-format learning curves
    :param diagnostics: Long-format diagnostics
    :param settings: The sweep's settings (thresholds, comparisons, bootstrap), from ``plan.json``
    """

    runs: pd.DataFrame
    curves: pd.DataFrame
    diagnostics: pd.DataFrame
    settings: dict[str, Any]


def read_monitor_curve(folder: Path) -> tuple[np.ndarray, np.ndarray]:
    """
    The training curve from SB3 Monitor files (all envs merged by wall time; timestep = cumulative length). A run
    resumed from a checkpoint at ``T`` timesteps has the episodes after it in ``from_<T>/`` (its clock restarts):
    their timesteps count on from ``T``, since the episodes running at the checkpoint were lost, not finished.

    :param folder: The run's ``monitor`` folder
    :return: ``(timesteps, returns)`` of each episode
    """
    resumed = [(int(path.name.split("_", 1)[1]), path) for path in folder.glob("from_*") if path.name[5:].isdigit()]
    timesteps, returns = [], []
    for start, segment in [(0, folder), *sorted(resumed)]:
        frames = []
        for path in sorted(segment.glob("*.monitor.csv")):
            frame = pd.read_csv(path, skiprows=1)
            if len(frame):
                frames.append(frame[["r", "l", "t"]])
        if frames:
            episodes = pd.concat(frames).sort_values("t", kind="stable")
            timesteps.append(start + np.cumsum(episodes["l"].to_numpy(dtype=np.float64)))
            returns.append(episodes["r"].to_numpy(dtype=np.float64))
    if not timesteps:
        return np.zeros(0), np.zeros(0)
    return np.concatenate(timesteps), np.concatenate(returns)


def read_eval_curve(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """
    :param path: ``evaluations.npz`` written by ``EvalCallback``
    :return: ``(timesteps, mean return per evaluation)``
    """
    if not path.is_file():
        return np.zeros(0), np.zeros(0)
    with np.load(path) as data:
        return data["timesteps"].astype(np.float64), data["results"].mean(axis=1).astype(np.float64)


def _label_the_final_flush(timesteps: pd.Series) -> pd.Series:
    """
    SB3 dumps ``time/total_timesteps`` before each update, so the last update's ``train/*`` values reach
    progress.csv after training, in a row without a timestep (``PolicyDiagnosticsCallback`` labels that row
    since 2026-12-21; run folders written before have it bare). That update ran at the last dumped timestep:
    rows after the last labelled one get it, instead of being dropped.

    :param timesteps: The file's timestep column
    :return: The column with its trailing gaps filled
    """
    labelled = timesteps.notna().to_numpy().nonzero()[0]
    if len(labelled) == 0 or labelled[-1] == len(timesteps) - 1:
        return timesteps
    filled = timesteps.copy()
    filled.iloc[labelled[-1] + 1 :] = timesteps.iloc[labelled[-1]]
    return filled


def _read_diagnostics(folder: Path) -> pd.DataFrame:
    frames = []
    for name, keys in (("progress.csv", _DIAGNOSTIC_KEYS), ("diagnostics.csv", None)):
        path = folder / name
        if not path.is_file() or path.stat().st_size == 0:
            continue
        try:
            frame = pd.read_csv(path)
        except pd.errors.EmptyDataError:
            continue
        except (pd.errors.ParserError, UnicodeDecodeError) as error:
            raise DamagedRunError(f"{path}: unreadable ({type(error).__name__}: {str(error).strip()})") from None
        column = next((c for c in _TIMESTEP_COLUMNS if c in frame.columns), None)
        if column is None:
            continue
        frame[column] = _label_the_final_flush(frame[column])
        chosen = [c for c in (keys or frame.columns) if c in frame.columns and c != column and c not in _NOT_DIAGNOSTICS]
        numeric = [c for c in chosen if pd.api.types.is_numeric_dtype(frame[c])]
        if not numeric:
            continue
        long = frame[[column, *numeric]].melt(id_vars=column, var_name="key", value_name="value").dropna()
        long = long.rename(columns={column: "timestep"})
        if name == "diagnostics.csv":
            long["key"] = "diag/" + long["key"].astype(str)
        frames.append(long)
    return _concat(frames, ["timestep", "key", "value"])


def run_metrics(
    train: tuple[np.ndarray, np.ndarray],
    evaluation: tuple[np.ndarray, np.ndarray],
    n_timesteps: int,
    threshold: float | None,
    env_id: str,
) -> dict[str, float]:
    """
    All per-run metrics (docs/experiments.md) from the training and evaluation curves.

    :param train: ``(timesteps, returns)`` of training episodes
    :param evaluation: ``(timesteps, mean returns)`` of evaluations
    :param n_timesteps: The run's length (censoring horizon)
    :param threshold: Return for time-to-threshold (None: not computed)
    :param env_id: For the normalised score
    :return: Metric name -> value
    """
    x, y = train
    ex, ey = evaluation
    std, detrended = metrics.smoothness(x, y)
    result = {
        "final_train_reward": metrics.final_train_reward(y),
        "final_eval_return": metrics.final_eval_return(ey),
        "t80": metrics.t80(x, y),
        "eval_t80": metrics.t80(ex, ey, window=1),
        "smoothness_std": std,
        "smoothness_detrended": detrended,
        "auc_train": metrics.area_under_curve(x, y),
        "auc_eval": metrics.area_under_curve(ex, ey),
        "n_episodes": float(y.size),
        "n_evaluations": float(ey.size),
    }
    result["normalized_final_eval"] = float(metrics.normalized_score(result["final_eval_return"], env_id))
    if threshold is not None:
        reached = metrics.time_to_threshold(x, y, threshold, horizon=n_timesteps)
        result.update(threshold=float(threshold), time_to_threshold=reached.time, threshold_reached=float(reached.observed))
    else:
        result.update(threshold=float("nan"), time_to_threshold=float("nan"), threshold_reached=float("nan"))
    return result


def collect(out_dir: str | Path) -> Tables:
    """
    Build the tables of a sweep folder (each planned run exactly once).

    :param out_dir: The sweep folder
    :return: :class:`Tables`
    """
    out_dir = Path(out_dir)
    runs, settings = load_plan(out_dir)
    thresholds: Mapping[str, float] = {**metrics.THRESHOLDS, **settings.get("thresholds", {})}
    rows: list[dict[str, Any]] = []
    curve_frames: list[pd.DataFrame] = []
    diag_frames: list[pd.DataFrame] = []
    for run in runs:
        folder = out_dir / run.run_id
        result = read_json(folder / RESULT_NAME) if folder.is_dir() else None
        status = "missing" if not folder.is_dir() else "unfinished" if result is None else str(result.get("status"))
        damage = _result_damage(folder, result)
        if damage:
            status, result = "damaged", None
        ident = {key: getattr(run, key) for key in _IDENT}
        row: dict[str, Any] = {**ident, "config": run.config_label, "status": status, "damage": damage}
        row.update({f"hp.{key}": value for key, value in run.point.items()})
        row.update(
            error=(result or {}).get("error") or "",
            wall_time_s=float((result or {}).get("wall_time_s", np.nan)),
            n_timesteps=run.n_timesteps,
            hyperparams=json.dumps(run.hyperparams, sort_keys=True),
        )
        if status == "ok":
            try:
                train, evaluation, diagnostics = _read_run_files(folder)
            except DamagedRunError as error:
                row.update(status="damaged", damage=str(error))
                rows.append(row)
                continue
            row.update(run_metrics(train, evaluation, run.n_timesteps, thresholds.get(run.env_id), run.env_id))
            for source, (x, y) in (("train", train), ("eval", evaluation)):
                if x.size:
                    curve_frames.append(pd.DataFrame({**ident, "source": source, "timestep": x, "value": y}))
            if len(diagnostics):
                diag_frames.append(diagnostics.assign(**ident))
        rows.append(row)
    curves = _concat(curve_frames, [*_IDENT, "source", "timestep", "value"])
    return Tables(pd.DataFrame(rows), curves, _concat(diag_frames, [*_IDENT, "timestep", "key", "value"]), settings)


Curve = tuple[np.ndarray, np.ndarray]


class DamagedRunError(ValueError):
    """A finished run's file cannot be read: the message names the file and what is wrong."""


def _result_damage(folder: Path, result: dict[str, Any] | None) -> str:
    """:return: Why the run's result.json is damaged (unreadable, or an unknown status), or ``""``"""
    path = folder / RESULT_NAME
    if result is None:
        return f"{path}: unreadable (not a JSON object)" if path.is_file() else ""
    if result.get("status") not in RESULT_STATUSES:
        return f"{path}: unknown status {result.get('status')!r} (allowed: {', '.join(RESULT_STATUSES)})"
    return ""


def _read_curve(path: Path, read: Callable[[Path], Curve]) -> Curve:
    """:raises DamagedRunError: Naming ``path`` when ``read`` cannot parse it (cut short, not the expected format)"""
    try:
        return read(path)
    except Exception as error:  # any failure to parse a file is reported against that file
        raise DamagedRunError(f"{path}: unreadable ({type(error).__name__}: {error})") from None


def _read_run_files(folder: Path) -> tuple[Curve, Curve, pd.DataFrame]:
    """
    The training and evaluation curves and the diagnostics of a finished run.

    :raises DamagedRunError: Naming the file, when one is missing, cut short or unparsable
    """
    monitor = folder / "monitor"
    if not monitor.is_dir() or not any(monitor.rglob("*.monitor.csv")):
        raise DamagedRunError(f"{monitor}: missing (no *.monitor.csv): the training curve is lost")
    train = _read_curve(monitor, read_monitor_curve)
    evaluation = _read_curve(folder / "evaluations.npz", read_eval_curve)
    return train, evaluation, _read_diagnostics(folder)


def _concat(frames: list[pd.DataFrame], columns: list[str]) -> pd.DataFrame:
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=columns)


def save_tables(tables: Tables, folder: str | Path) -> dict[str, Path]:
    """
    Save the tables as Parquet (CSV when pyarrow is not installed).

    :param tables: From :func:`collect`
    :param folder: Destination (created)
    :return: Table name -> file written
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    parquet = importlib.util.find_spec("pyarrow") is not None
    written = {}
    for name, frame in (("runs", tables.runs), ("curves", tables.curves), ("diagnostics", tables.diagnostics)):
        path = folder / f"{name}.{'parquet' if parquet else 'csv'}"
        frame = frame.copy()
        for column in frame.columns:  # grid values can be lists: Parquet needs one type per column
            if column.startswith("hp.") and frame[column].map(lambda v: isinstance(v, (list, dict))).any():
                frame[column] = frame[column].map(json.dumps)
        if parquet:
            frame.to_parquet(path, index=False)
        else:
            frame.to_csv(path, index=False)
        written[name] = path
    return written
