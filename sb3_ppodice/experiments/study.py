"""
The step-size study (issue 6, part 4) as a sweep kind: ``kind: stepsize_study`` in a sweep spec.

Step sizes (learning rates) are drawn log-uniformly in ``[low, high]`` from the study's seed; every
algorithm x optimiser (SGD / RMSprop / Adam) x policy parameterisation (softmax on a Discrete env, squashed
Gaussian on a Box env) x step size x seed is one run of the ordinary harness (same runner, run folders,
``result.json``, resume and collect). Each run trains until the return lower bound
``mean - 3 sd / sqrt(n)`` of its last ``n`` training returns reaches the threshold
(:class:`~sb3_ppodice.common.callbacks.StopTrainingOnRewardLowerBound`) or until an iteration / timestep cap,
and records the discretised entropy of each update (``diagnostics.csv``).

This module holds the study's spec block (:func:`parse_study_block`), its expansion (:func:`expand_study`),
the outcome logic (:func:`outcomes`: success, or censored at the cap), the tables (:func:`collect_study`)
and the report section (:func:`add_report_section`). The figures are in :mod:`sb3_ppodice.experiments.plots`.
"""

from __future__ import annotations

import copy
import importlib.util
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sb3_ppodice.experiments import integration
from sb3_ppodice.experiments.spec import (
    RunSpec,
    SpecError,
    SweepSpec,
    check_env,
    check_keys,
    is_int,
    is_number,
    as_mapping,
    positive_int,
    string_hint,
    config_hash,
)

__all__ = [
    "OPTIMIZERS",
    "PARAMETERISATIONS",
    "STUDY_KEYS",
    "StudyTables",
    "add_report_section",
    "check_study_algorithms",
    "collect_study",
    "complete_spec",
    "expand_study",
    "find_cliffs",
    "log_uniform_step_sizes",
    "outcomes",
    "parse_study_block",
    "study_plan_lines",
    "summarise",
]

#: Optimiser name -> the class PPO / PPODICE get as ``policy_kwargs.optimizer_class`` (REINFORCE: ``optimizer``).
OPTIMIZERS: dict[str, str] = {"sgd": "torch.optim.SGD", "rmsprop": "torch.optim.RMSprop", "adam": "torch.optim.Adam"}

#: Parameterisation -> the policy (alias or dotted class), the action space it needs and the default env.
PARAMETERISATIONS: dict[str, dict[str, str]] = {
    "softmax": {"policy": "MlpPolicy", "action_space": "Discrete", "env": "sb3_ppodice/TwoGoalDiscrete-v0"},
    "squashed_gaussian": {
        "policy": "sb3_ppodice.common.policies.SquashedGaussianActorCriticPolicy",
        "action_space": "Box",
        "env": "sb3_ppodice/TwoGoal-v0",
    },
}

STUDY_KEYS: dict[str, str] = {
    "step_sizes": "mapping {low, high, n}: n step sizes drawn log-uniformly in [low, high] (0 < low < high)",
    "seed": "seed of the step-size draws (numpy default_rng), a non-negative integer; default 0",
    "optimizers": f"non-empty list of {list(OPTIMIZERS)}; default [adam]",
    "parameterisations": f"non-empty list of {list(PARAMETERISATIONS)}; default [softmax]",
    "envs": "mapping parameterisation -> env id (default: softmax on TwoGoalDiscrete, squashed_gaussian on TwoGoal)",
    "threshold": "return threshold of the lower-bound rule mean - 3 sd / sqrt(n) >= threshold (required)",
    "n_episodes": "n, the number of most recent training episodes in the lower bound (>= 2); default 20",
    "max_iterations": "iteration cap (policy updates per run), a positive integer or null (only the timestep cap)",
}
_STEP_KEYS = ("low", "high", "n")
# Hyperparameters the study sets itself (per run), so a spec or --set may not.
_SET_BY_STUDY = ("learning_rate", "policy", "optimizer")
_SIGNIFICANT_DIGITS = 4
_STUDY_SUFFIX = "study"


# --------------------------------------------------------------------------------------------------------------------
# Spec


def log_uniform_step_sizes(low: float, high: float, n: int, seed: int) -> list[float]:
    """
    ``n`` step sizes drawn log-uniformly in ``[low, high]`` with ``numpy.random.default_rng(seed)``, sorted, each
    rounded to 4 significant digits (readable run labels) and kept inside the range.

    :param low: Smallest step size, > 0
    :param high: Largest step size, > low
    :param n: Number of draws, >= 1
    :param seed: Seed of the generator
    :return: The step sizes, ascending
    """
    if not 0 < low < high:
        raise ValueError(f"need 0 < low < high, got low={low!r}, high={high!r}")
    if n < 1:
        raise ValueError(f"n={n!r}: need at least one step size")
    u = np.sort(np.random.default_rng(seed).uniform(size=n))
    values = np.exp(math.log(low) + u * (math.log(high) - math.log(low)))
    return [min(high, max(low, float(f"{value:.{_SIGNIFICANT_DIGITS}g}"))) for value in values]


def _name_list(value: Any, key: str, allowed: Sequence[str], source: str | None) -> list[str]:
    if not isinstance(value, list) or not value:
        raise SpecError(key, f"{value!r}: expected a non-empty list of {list(allowed)}", source)
    for index, name in enumerate(value):
        if name not in allowed:
            raise SpecError(f"{key}[{index}]", f"{name!r}; allowed: {list(allowed)}", source)
    if len(set(value)) != len(value):
        raise SpecError(key, f"duplicates in {value}", source)
    return list(value)


def _positive_number(value: Any, key: str, source: str | None) -> float:
    if not is_number(value) or value <= 0:
        raise SpecError(key, f"{value!r} is not a positive number{string_hint(value)}", source)
    return float(value)


def _parse_envs(data: Any, parameterisations: Sequence[str], source: str | None) -> dict[str, str]:
    """``study.envs``: each chosen parameterisation's env (default or given), registered, with the right actions."""
    env_data = as_mapping(data or {}, "study.envs", source)
    check_keys(env_data, list(PARAMETERISATIONS), "study.envs.", source)
    envs = {name: str(env_data.get(name, PARAMETERISATIONS[name]["env"])) for name in parameterisations}
    for name, env_id in envs.items():
        key = f"study.envs.{name}"
        check_env(env_id, key, source)
        kind, needed = integration.action_space_kind(env_id), PARAMETERISATIONS[name]["action_space"]
        if kind != needed:
            raise SpecError(key, f"{name} needs a {needed} action space, {env_id} has {kind}", source)
    if len(set(envs.values())) != len(envs):
        raise SpecError("study.envs", "each parameterisation needs its own env", source)
    return envs


def complete_spec(spec: dict[str, Any], source: str | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
    """
    Parse a ``stepsize_study`` spec's ``study`` block and derive ``envs``, ``thresholds`` and ``diagnostics`` from it
    (each an error if also given, naming the key).

    :return: ``(the spec completed, the study block)``
    """
    if "study" not in spec:
        raise SpecError("study", "missing: kind stepsize_study needs a study block", source)
    for key, why in (("envs", "study.parameterisations and study.envs"), ("thresholds", "study.threshold")):
        if key in spec:
            raise SpecError(key, f"not allowed in a stepsize_study: it is derived from {why}", source)
    if spec.get("diagnostics", True) is not True:
        raise SpecError("diagnostics", "a stepsize_study records the entropy trace: diagnostics must be true", source)
    study = parse_study_block(spec["study"], source)
    envs = list(dict.fromkeys(study["envs"][name] for name in study["parameterisations"]))
    completed = {**spec, "envs": envs, "diagnostics": True, "thresholds": {env_id: study["threshold"] for env_id in envs}}
    return completed, study


def parse_study_block(data: Any, source: str | None = None) -> dict[str, Any]:
    """
    Validate a spec's ``study`` block and draw its step sizes.

    :param data: The block (plain data)
    :param source: The spec file, for messages
    :return: Plain data: the block with its defaults filled in and ``learning_rates`` (the drawn step sizes)
    :raises SpecError: Naming the key (``study.step_sizes.high``, ``study.optimizers[1]``, ...)
    """
    block = as_mapping(data, "study", source)
    check_keys(block, STUDY_KEYS, "study.", source)
    for required in ("step_sizes", "threshold"):
        if required not in block:
            raise SpecError(f"study.{required}", f"missing; expected {STUDY_KEYS[required]}", source)
    steps = as_mapping(block["step_sizes"], "study.step_sizes", source)
    check_keys(steps, _STEP_KEYS, "study.step_sizes.", source)
    for required in _STEP_KEYS:
        if required not in steps:
            raise SpecError(f"study.step_sizes.{required}", f"missing; expected {STUDY_KEYS['step_sizes']}", source)
    low = _positive_number(steps["low"], "study.step_sizes.low", source)
    high = _positive_number(steps["high"], "study.step_sizes.high", source)
    if not high > low:
        raise SpecError("study.step_sizes.high", f"{high!r} must be greater than low ({low!r})", source)
    n = positive_int(steps["n"], "study.step_sizes.n", source)
    seed = block.get("seed", 0)
    if not (is_number(seed) and is_int(seed)) or seed < 0:
        raise SpecError("study.seed", f"{seed!r} is not a non-negative integer{string_hint(seed)}", source)
    optimizers = _name_list(block.get("optimizers", ["adam"]), "study.optimizers", list(OPTIMIZERS), source)
    parameterisations = _name_list(
        block.get("parameterisations", ["softmax"]), "study.parameterisations", list(PARAMETERISATIONS), source
    )
    envs = _parse_envs(block.get("envs"), parameterisations, source)
    threshold = block["threshold"]
    if not is_number(threshold):
        raise SpecError("study.threshold", f"{threshold!r} is not a number{string_hint(threshold)}", source)
    n_episodes = positive_int(block.get("n_episodes", 20), "study.n_episodes", source)
    if n_episodes < 2:
        raise SpecError("study.n_episodes", f"{n_episodes}: the lower bound needs at least 2 episodes", source)
    max_iterations = block.get("max_iterations")
    if max_iterations is not None:
        max_iterations = positive_int(max_iterations, "study.max_iterations", source)
    learning_rates = log_uniform_step_sizes(low, high, n, int(seed))
    if len(set(learning_rates)) != n:
        raise SpecError("study.step_sizes", f"{n} draws collide after rounding: widen [low, high] or lower n", source)
    return {
        "step_sizes": {"low": low, "high": high, "n": n},
        "seed": int(seed),
        "optimizers": optimizers,
        "parameterisations": parameterisations,
        "envs": envs,
        "threshold": float(threshold),
        "n_episodes": n_episodes,
        "max_iterations": max_iterations,
        "learning_rates": learning_rates,
    }


def _takes_optimizer_name(class_name: str) -> bool:
    """REINFORCE-style algorithms take the optimiser as ``optimizer="sgd"|...``; SB3's through policy_kwargs."""
    return "optimizer" in integration.hyperparameter_defaults(class_name)


def check_study_algorithms(algorithms: Mapping[str, Mapping[str, Any]], source: str | None = None) -> None:
    """
    The study's rules on ``algorithms``: on-policy algorithms only, no ``grid`` (the study is the grid), and none
    of the hyperparameters the study sets per run (learning_rate, policy, the optimiser).

    :param algorithms: Parsed ``algorithms`` block
    :param source: The spec file, for messages
    :raises SpecError: Naming the key
    """
    from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm

    for algo, entry in algorithms.items():
        where = f"algorithms.{algo}"
        if not issubclass(integration.algorithm_class(entry["class"]), OnPolicyAlgorithm):
            raise SpecError(where, "a stepsize_study needs an on-policy algorithm (e.g. ppo, ppodice, reinforce)", source)
        if entry.get("grid"):
            raise SpecError(where + ".grid", "not allowed in a stepsize_study: the study sweeps the step size", source)
        for name, value in entry.get("hyperparams", {}).items():
            _check_not_study_key(name, value, f"{where}.hyperparams.{name}", source)


def _check_not_study_key(name: str, value: Any, key: str, source: str | None) -> None:
    if name in _SET_BY_STUDY:
        raise SpecError(key, f"{name!r} is set by the study (study.step_sizes / optimizers / parameterisations)", source)
    if name == "policy_kwargs" and isinstance(value, Mapping) and "optimizer_class" in value:
        raise SpecError(key + ".optimizer_class", "set by the study (study.optimizers)", source)


def expand_study(sweep: SweepSpec, overrides: Mapping[str, Mapping[str, Any]] | None = None) -> list[RunSpec]:
    """
    One :class:`RunSpec` per algorithm x parameterisation x optimiser x step size x seed (in that nesting order),
    each with the study's stopping rule. Hyperparameters: the selected file entry < the spec's fixed
    ``hyperparams`` < ``overrides`` < the study's (policy, learning_rate, optimiser).

    :param sweep: A validated spec of kind ``stepsize_study``
    :param overrides: Command-line overrides (may not touch what the study sets)
    :return: The runs; ids are unique
    :raises SpecError: If a resolved configuration is invalid
    """
    study = sweep.study
    version = integration.package_version()
    stopping = {key: study[key] for key in ("threshold", "n_episodes", "max_iterations")}
    runs: list[RunSpec] = []
    for algo, entry in sweep.algorithms.items():
        extra = copy.deepcopy(dict((overrides or {}).get(algo, {})))
        for name, value in extra.items():
            _check_not_study_key(name, value, f"--set {algo}.{name}", None)
        by_name = _takes_optimizer_name(entry["class"])
        for parameterisation in study["parameterisations"]:
            env_id = study["envs"][parameterisation]
            base, source = integration.load_entry(algo, entry["class"], env_id, entry["hyperparams_file"])
            for optimizer in study["optimizers"]:
                for learning_rate in study["learning_rates"]:
                    hyperparams = copy.deepcopy(base)
                    hyperparams.update(copy.deepcopy(entry["hyperparams"]))
                    hyperparams.update(copy.deepcopy(extra))
                    hyperparams["policy"] = PARAMETERISATIONS[parameterisation]["policy"]
                    hyperparams["learning_rate"] = learning_rate
                    if by_name:
                        hyperparams["optimizer"] = optimizer
                    else:
                        policy_kwargs = dict(hyperparams.get("policy_kwargs") or {})
                        hyperparams["policy_kwargs"] = {**policy_kwargs, "optimizer_class": OPTIMIZERS[optimizer]}
                    hyperparams["n_timesteps"] = sweep.n_timesteps[env_id]
                    point = {"learning_rate": learning_rate, "optimizer": optimizer, "parameterisation": parameterisation}
                    try:
                        hyperparams = integration.validate_hyperparams(algo, entry["class"], hyperparams, env_id)
                    except ValueError as error:
                        raise SpecError(f"algorithms.{algo}", f"on {env_id}, {point}: {error}", sweep.source) from None
                    for seed in sweep.seeds:
                        run = RunSpec(
                            sweep=sweep.name,
                            algo=algo,
                            algo_class=entry["class"],
                            env_id=env_id,
                            seed=seed,
                            n_timesteps=sweep.n_timesteps[env_id],
                            hyperparams=hyperparams,
                            point=dict(point),
                            evaluation=sweep.evaluation,
                            diagnostics=True,
                            hyperparams_source=source,
                            package_version=version,
                            stopping=dict(stopping),
                        )
                        runs.append(RunSpec.from_dict({**run.to_dict(), "config_hash": config_hash(run.to_dict())}))
    ids = [run.run_id for run in runs]
    assert len(set(ids)) == len(ids), "run ids must be unique"
    return runs


def study_plan_lines(sweep: SweepSpec, runs: Sequence[RunSpec]) -> list[str]:
    """
    :param sweep: A spec of kind ``stepsize_study``
    :param runs: Its runs
    :return: The dry run's lines about the study (its product, the drawn step sizes, the stopping rule)
    """
    study = sweep.study
    steps = study["step_sizes"]
    cap = f"{study['max_iterations']} iterations" if study["max_iterations"] else "no iteration cap"
    return [
        f"  step-size study: {len(sweep.algorithms)} algorithms {list(sweep.algorithms)} x {len(study['optimizers'])} "
        f"optimisers {study['optimizers']} x {len(study['parameterisations'])} parameterisations "
        f"{study['parameterisations']} x {steps['n']} step sizes x {len(sweep.seeds)} seeds {sweep.seeds} = {len(runs)} runs",
        f"  step sizes, log-uniform in [{steps['low']:g}, {steps['high']:g}] (seed {study['seed']}): "
        + ", ".join(f"{value:.4g}" for value in study["learning_rates"]),
        f"  envs: {study['envs']}",
        f"  each run stops when mean - 3 sd / sqrt(n) of its last n = {study['n_episodes']} training returns >= "
        f"{study['threshold']:g}, else at {cap} or the timestep cap below; the cost below assumes every run "
        "reaches the timestep cap (an upper bound)",
    ]


# --------------------------------------------------------------------------------------------------------------------
# Outcomes and tables


def _truthy(value: Any) -> bool:
    """True / 1 (JSON booleans, or numbers after a CSV round trip); NaN, None and anything else: False."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    return isinstance(value, (int, float, np.number)) and float(value) == 1.0


def outcomes(frame: pd.DataFrame) -> pd.DataFrame:
    """
    Success or censoring per run. A finished run (``status == "ok"``) either reached the threshold (success:
    ``iterations_to_threshold`` is the iteration during which the rule was met, ``steps_to_threshold`` the env
    steps) or did not (``censored``: the true time exceeds the cap, and the columns hold the iterations / steps
    it ran, a lower bound). Runs that did not finish are neither, with NaN times.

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
    out["reached"] = reached  # one dtype (bool) for Parquet; False for runs that did not finish
    out["success"] = reached
    out["censored"] = censored
    return out


_CELL = ["algo", "optimizer", "parameterisation", "env_id"]


def summarise(frame: pd.DataFrame) -> pd.DataFrame:
    """
    One row per algorithm x optimiser x parameterisation x step size: seeds that reached the threshold, the median
    iterations / steps to threshold with censored runs counted as infinite (so the median is infinite when half
    or more of the finished seeds did not reach it), mean final return and final normalised entropy.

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
            values = (
                pd.to_numeric(finished[column], errors="coerce").to_numpy(dtype=float) if column in finished else np.zeros(0)
            )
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
        row: dict[str, Any] = dict(zip(_CELL, keys))
        finite = group[np.isfinite(group["median_iterations"])]
        row.update(best_learning_rate=np.nan, best_median_iterations=np.nan, best_mean_final_entropy_normalized=np.nan)
        row.update(cliff_learning_rate=np.nan, cliff_success_rate=np.nan, cliff_mean_final_return=np.nan)
        row["cliff_mean_final_entropy_normalized"] = np.nan
        if len(finite):
            best = finite.loc[finite["median_iterations"].idxmin()]
            row.update(
                best_learning_rate=best["learning_rate"],
                best_median_iterations=best["median_iterations"],
                best_mean_final_entropy_normalized=best["mean_final_entropy_normalized"],
            )
            above = group[(group["learning_rate"] > best["learning_rate"]) & (group["success_rate"] < 0.5)]
            if len(above):
                cliff = above.iloc[0]
                row.update(
                    cliff_learning_rate=cliff["learning_rate"],
                    cliff_success_rate=cliff["success_rate"],
                    cliff_mean_final_return=cliff["mean_final_return"],
                    cliff_mean_final_entropy_normalized=cliff["mean_final_entropy_normalized"],
                )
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


_ENTROPY_COLUMNS = ["run_id", "algo", "optimizer", "parameterisation", "learning_rate", "seed", "iteration", "timesteps"]


def _read_entropy(path: Path, finished: bool = True) -> pd.DataFrame:
    """The discretised entropy per update from a run's ``diagnostics.csv`` (empty for an unfinished run)."""
    if not finished or not path.is_file() or path.stat().st_size == 0:
        return pd.DataFrame(columns=["iteration", "timesteps", "entropy", "entropy_normalized"])
    frame = pd.read_csv(path)
    # the diagnostics CSV also has the differential "entropy": the study's entropy is the discretised one
    frame = frame.drop(columns=[c for c in ("entropy", "entropy_normalized") if c in frame])
    frame = frame.rename(columns={"discretized_entropy": "entropy", "discretized_entropy_normalized": "entropy_normalized"})
    for column in ("entropy", "entropy_normalized"):
        if column not in frame:
            frame[column] = np.nan
    return frame[["iteration", "timesteps", "entropy", "entropy_normalized"]]


def collect_study(out_dir: str | Path, tables: Any = None) -> StudyTables:
    """
    The study's tables from a sweep folder (rebuildable at any time from the run folders alone).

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
            for column in ("run_id", "algo", "optimizer", "parameterisation", "learning_rate", "seed"):
                entropy[column] = row[column]
            traces.append(entropy)
    runs = outcomes(pd.DataFrame(rows)) if rows else pd.DataFrame()
    entropy_frame = (
        pd.concat(traces, ignore_index=True)[[*_ENTROPY_COLUMNS, "entropy", "entropy_normalized"]]
        if traces
        else pd.DataFrame(columns=[*_ENTROPY_COLUMNS, "entropy", "entropy_normalized"])
    )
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
    for name, frame in (
        ("runs", study.runs),
        ("entropy", study.entropy),
        ("summary", study.summary),
        ("cliffs", study.cliffs),
    ):
        path = folder / f"{_STUDY_SUFFIX}_{name}.{'parquet' if parquet else 'csv'}"
        if parquet:
            frame.to_parquet(path, index=False)
        else:
            frame.to_csv(path, index=False)
        written[f"{_STUDY_SUFFIX}_{name}"] = path
    return written


# --------------------------------------------------------------------------------------------------------------------
# Report section


def _cells(runs: pd.DataFrame) -> list[tuple[str, str]]:
    return sorted({(str(row.optimizer), str(row.parameterisation)) for row in runs.itertuples()})


def _study_figures(study: StudyTables, folder: Path) -> list[tuple[Path, str]]:
    """The four figures of the study, as PNG files in ``folder``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sb3_ppodice.experiments import plots

    folder.mkdir(parents=True, exist_ok=True)
    runs = study.runs[study.runs["status"] == "ok"]
    algos = sorted(runs["algo"].unique())
    cells = _cells(runs)
    written: list[tuple[Path, str]] = []

    def save(fig: Any, name: str, caption: str) -> None:
        path = folder / f"{name}.png"
        fig.tight_layout()
        fig.savefig(path, dpi=90)
        plt.close(fig)
        written.append((path, caption))

    def grid(n_rows: int) -> tuple[Any, Any]:
        return plt.subplots(
            n_rows, len(cells), figsize=(3.8 * len(cells), 3.1 * n_rows), squeeze=False, sharex=True, sharey=False
        )

    fig, axes = grid(len(algos))
    for i, algo in enumerate(algos):
        for j, (optimizer, parameterisation) in enumerate(cells):
            part = runs[(runs.algo == algo) & (runs.optimizer == optimizer) & (runs.parameterisation == parameterisation)]
            plots.plot_iterations_to_threshold(
                axes[i][j],
                part["learning_rate"],
                part["iterations_to_threshold"],
                part["success"],
                title=f"{algo} / {optimizer} / {parameterisation}",
            )
    save(
        fig,
        "study_iterations",
        "Iterations to threshold vs step size (log-log); failures are censored at the iterations they ran",
    )

    for name, column, ylabel, caption in (
        ("study_final_return", "final_return", "final return (mean of the last n)", "Final training return vs step size"),
        (
            "study_final_entropy",
            "final_entropy_normalized",
            "final entropy / max entropy",
            "Final discretised entropy (normalised) vs step size, per algorithm",
        ),
    ):
        fig, axes = grid(1)
        for j, (optimizer, parameterisation) in enumerate(cells):
            part = runs[(runs.optimizer == optimizer) & (runs.parameterisation == parameterisation)]
            series = {
                algo: (group["learning_rate"].to_numpy(float), group[column].to_numpy(float))
                for algo, group in part.groupby("algo", sort=True)
            }
            draw = plots.plot_final_return if column == "final_return" else plots.plot_final_entropy
            draw(axes[0][j], series, title=f"{optimizer} / {parameterisation}", ylabel=ylabel)
        save(fig, name, caption + " (one dot per seed, line: median)")

    fig, axes = grid(len(algos))
    entropy = study.entropy
    for i, algo in enumerate(algos):
        for j, (optimizer, parameterisation) in enumerate(cells):
            part = entropy[
                (entropy.algo == algo) & (entropy.optimizer == optimizer) & (entropy.parameterisation == parameterisation)
            ]
            traces = [
                (
                    float(group["learning_rate"].iloc[0]),
                    group["iteration"].to_numpy(float),
                    group["entropy_normalized"].to_numpy(float),
                )
                for _, group in part.groupby("run_id", sort=True)
            ]
            plots.plot_entropy_traces(axes[i][j], traces, title=f"{algo} / {optimizer} / {parameterisation}")
    save(fig, "study_entropy", "Discretised entropy (normalised) over iterations, one line per run, coloured by step size")
    return written


def _fmt(value: Any, digits: int = 3) -> str:
    number = float(value)
    if math.isnan(number):
        return "n/a"
    if math.isinf(number):
        return "censored"
    return f"{number:.{digits}g}"


def study_findings(study: StudyTables) -> list[str]:
    """
    :param study: From :func:`collect_study`
    :return: One sentence per algorithm x optimiser x parameterisation: the fastest step size and where (whether)
        a cliff appears, in plain words
    """
    lines = []
    for row in study.cliffs.itertuples():
        cell = f"**{row.algo} / {row.optimizer} / {row.parameterisation}**"
        part = study.summary[
            (study.summary.algo == row.algo)
            & (study.summary.optimizer == row.optimizer)
            & (study.summary.parameterisation == row.parameterisation)
        ]
        reached = f"{int(part['n_success'].sum())}/{int(part['n_ok'].sum())} finished runs reached the threshold"
        if math.isnan(row.best_learning_rate):
            lines.append(f"{cell}: {reached}; no step size reached it for half of its seeds: no optimum, no cliff to see.")
            continue
        text = (
            f"{cell}: {reached}; fastest at step size {_fmt(row.best_learning_rate, 4)} "
            f"(median {_fmt(row.best_median_iterations)} iterations, final entropy "
            f"{_fmt(row.best_mean_final_entropy_normalized)} of the maximum)"
        )
        if math.isnan(row.cliff_learning_rate):
            text += "; no larger step size fails for half of its seeds: no cliff within the range."
        else:
            text += (
                f"; cliff at {_fmt(row.cliff_learning_rate, 4)}: {_fmt(row.cliff_success_rate * 100, 3)} % of the seeds "
                f"reach the threshold, mean final return {_fmt(row.cliff_mean_final_return)}, final entropy "
                f"{_fmt(row.cliff_mean_final_entropy_normalized)} of the maximum."
            )
        lines.append(text)
    return lines or ["No finished runs yet."]


def add_report_section(doc: Any, tables: Any, out_dir: str | Path) -> tuple[list[Path], dict[str, Path]]:
    """
    Add the step-size study's section to a sweep report: its findings, tables and four figures (written to
    ``figures/study_*.png``; the tables to ``tables/study_*``).

    :param doc: The report document (``heading``, ``text``, ``table``, ``figure``)
    :param tables: The sweep's :class:`~sb3_ppodice.experiments.collect.Tables`
    :param out_dir: The sweep folder
    :return: ``(figures, table files)``
    """
    out_dir = Path(out_dir)
    study = collect_study(out_dir, tables)
    files = save_study_tables(study, out_dir / "tables")
    settings = dict(tables.settings.get("study") or {})
    doc.heading("Step-size study")
    steps = settings.get("step_sizes", {})
    cap = settings.get("max_iterations")
    doc.text(
        f"{len(study.runs)} runs: algorithms x optimisers {settings.get('optimizers')} x parameterisations "
        f"{settings.get('parameterisations')} x {steps.get('n')} step sizes drawn log-uniformly in "
        f"[{steps.get('low')}, {steps.get('high')}] (seed {settings.get('seed')}) x seeds. A run succeeds when "
        f"mean - 3 sd / sqrt(n) of its last n = {settings.get('n_episodes')} training returns reaches "
        f"{settings.get('threshold')}; otherwise it is censored at "
        f"{f'{cap} iterations or ' if cap else ''}the timestep cap (its time to threshold is only known to exceed "
        "what it ran). Median times count censored runs as infinite ('censored' below). The cliff is the first step "
        "size above the fastest one at which fewer than half of the seeds reach the threshold."
    )
    doc.heading("Findings", 3)
    for line in study_findings(study):
        doc.text(line)
    doc.heading("Per step size", 3)
    doc.table(study.summary)
    doc.heading("Per run", 3)
    doc.table(
        study.runs,
        [
            "algo",
            "optimizer",
            "parameterisation",
            "learning_rate",
            "seed",
            "status",
            "success",
            "censored",
            "iterations_to_threshold",
            "steps_to_threshold",
            "final_return",
            "final_entropy_normalized",
        ],
    )
    figures: list[Path] = []
    if len(study.runs) and study.runs["status"].eq("ok").any():
        for path, caption in _study_figures(study, out_dir / "figures"):
            doc.figure(path, caption)
            figures.append(path)
    return figures, files
