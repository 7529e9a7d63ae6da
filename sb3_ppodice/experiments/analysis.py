"""
Tables from the runs table (pure functions over DataFrames): per-configuration statistics, the best configuration
per algorithm and env, the pre-declared family of comparisons, the reliability ranking, normalised-score aggregates
and plain-language answers.
"""

from __future__ import annotations

import math
import zlib
from typing import Any

import numpy as np
import pandas as pd

from sb3_ppodice.experiments import stats

__all__ = [
    "BEST_COLUMNS",
    "COMPARISON_COLUMNS",
    "GROUP_COLUMNS",
    "answers",
    "best_configs",
    "comparison_table",
    "group_columns",
    "group_rng",
    "group_table",
    "normalized_aggregate",
    "reliability_ranking",
    "run_values",
]


def group_rng(seed: int, *key: Any) -> np.random.Generator:
    """A generator fixed by the sweep's bootstrap seed and the group's identity (independent of table order)."""
    return np.random.default_rng([seed, zlib.crc32("/".join(map(str, key)).encode())])


#: The per-configuration table's columns as the report shows them (the grid's ``hp.*`` columns after the id)
GROUP_COLUMNS = (
    "n_runs n_ok n_failed eval_mean eval_std eval_cv eval_cv_flag eval_iqm eval_iqm_low eval_iqm_high "
    "train_mean train_std t80_median threshold threshold_reached time_to_threshold_median "
    "smoothness_std_mean smoothness_detrended_mean auc_train_mean normalized_final_eval_mean "
    "wall_time_s_mean"
).split()


def group_columns(groups: pd.DataFrame) -> list[str]:
    """:return: The columns of :func:`group_table` the report shows, in order: ids, the grid's keys, results"""
    return ["env_id", "algo", "config_hash", *(c for c in groups.columns if c.startswith("hp.")), *GROUP_COLUMNS]


def group_table(runs: pd.DataFrame, n_resamples: int = 2000, seed: int = 0) -> pd.DataFrame:
    """
    One row per (algorithm, env, configuration): counts, across-seed statistics and interval estimates.

    :param runs: The runs table (``collect``)
    :param n_resamples: Bootstrap resamples
    :param seed: Bootstrap seed
    :return: The table (sorted by env, algorithm, configuration)
    """
    rows = []
    hp_columns = [column for column in runs.columns if column.startswith("hp.")]
    for (algo, env_id, config_hash), group in runs.groupby(["algo", "env_id", "config_hash"], sort=True):
        ok = group[group["status"] == "ok"]
        row: dict[str, Any] = {"algo": algo, "env_id": env_id, "config_hash": config_hash, "config": group["config"].iloc[0]}
        row.update({column: group[column].iloc[0] for column in hp_columns})
        row.update(n_runs=len(group), n_ok=len(ok), n_failed=int((group["status"] == "failed").sum()))
        for metric, prefix in (("final_eval_return", "eval"), ("final_train_reward", "train")):
            values = _values(ok, metric)
            summary = stats.seed_summary(values)
            row.update({f"{prefix}_{name}": summary[name] for name in ("mean", "std", "sem", "cv", "cv_flag")})
            rng = group_rng(seed, algo, env_id, config_hash, metric)
            point, (low, high) = stats.bootstrap_ci(values, stats.iqm, n_resamples, rng=rng)
            row.update({f"{prefix}_iqm": point, f"{prefix}_iqm_low": low, f"{prefix}_iqm_high": high})
        for metric in "t80 smoothness_std smoothness_detrended auc_train auc_eval normalized_final_eval wall_time_s".split():
            values = _values(ok, metric)
            average, name = (np.nanmedian, "median") if metric == "t80" else (np.nanmean, "mean")
            row[f"{metric}_{name}"] = float(average(values)) if np.isfinite(values).any() else float("nan")
        row.update(threshold=float("nan"), threshold_reached=0, time_to_threshold_median=float("nan"))
        if "threshold_reached" in ok and len(ok) and ok["threshold_reached"].notna().all():
            median, _ = stats.censored_median(ok["time_to_threshold"], ok["threshold_reached"].astype(bool))
            reached = int(ok["threshold_reached"].sum())
            row.update(threshold=float(ok["threshold"].iloc[0]), threshold_reached=reached, time_to_threshold_median=median)
        rows.append(row)
    return pd.DataFrame(rows)


#: The best-configuration table's columns as the report shows them
BEST_COLUMNS = (
    "env_id algo config n_ok eval_mean eval_std eval_cv eval_cv_flag eval_iqm eval_iqm_low eval_iqm_high "
    "train_mean t80_median threshold_reached time_to_threshold_median"
).split()


def best_configs(groups: pd.DataFrame, metric: str = "final_eval_return") -> pd.DataFrame:
    """
    Per (algorithm, env): the configuration with a finished run and the highest mean ``metric`` (ties: lower std, hash).

    :param groups: From :func:`group_table`
    :param metric: ``final_eval_return`` or ``final_train_reward``
    :return: The chosen rows of ``groups``
    """
    prefix = "eval" if metric == "final_eval_return" else "train"
    eligible = groups[groups["n_ok"] > 0].copy()
    if eligible.empty:
        return eligible
    eligible["_std"] = eligible[f"{prefix}_std"].fillna(np.inf)
    eligible = eligible.sort_values(
        ["env_id", "algo", f"{prefix}_mean", "_std", "config_hash"], ascending=[True, True, False, True, True]
    )
    return eligible.groupby(["env_id", "algo"], sort=True).head(1).drop(columns="_std").reset_index(drop=True)


def _values(frame: pd.DataFrame, metric: str) -> np.ndarray:
    return frame[metric].to_numpy(dtype=float) if metric in frame else np.zeros(0)


def run_values(runs: pd.DataFrame, algo: str, env_id: str, config_hash: str, metric: str) -> np.ndarray:
    """:return: ``metric`` of the finished runs of one configuration"""
    ok = runs[(runs["algo"] == algo) & (runs["env_id"] == env_id) & (runs["config_hash"] == config_hash)]
    return ok.loc[ok["status"] == "ok", metric].to_numpy(dtype=float)


#: The comparison table's columns as the report shows them
COMPARISON_COLUMNS = (
    "env_id algo baseline difference difference_low difference_high cohens_d hedges_g "
    "probability_of_improvement mann_whitney_u mann_whitney_p mann_whitney_p_holm welch_t welch_p "
    "welch_p_holm n_a n_b smallest_possible_p"
).split()


def comparison_table(
    runs: pd.DataFrame,
    best: pd.DataFrame,
    baseline: str,
    metric: str = "final_eval_return",
    n_resamples: int = 2000,
    seed: int = 0,
) -> pd.DataFrame:
    """
    The pre-declared family: per env, each algorithm's best configuration against the baseline's (Holm within it).

    :param runs: The runs table
    :param best: From :func:`best_configs`
    :param baseline: The baseline algorithm (``ppodice`` by default in a spec)
    :param metric: The compared per-run metric
    :param n_resamples: Bootstrap resamples
    :param seed: Bootstrap seed
    :return: One row per comparison
    """
    rows = []
    for env_id, chosen in best.groupby("env_id", sort=True):
        base = chosen[chosen["algo"] == baseline]
        if base.empty:
            continue
        b = run_values(runs, baseline, env_id, base["config_hash"].iloc[0], metric)
        for _, other in chosen[chosen["algo"] != baseline].iterrows():
            a = run_values(runs, other["algo"], env_id, other["config_hash"], metric)
            result = stats.compare(a, b, n_resamples=n_resamples, rng=group_rng(seed, "compare", env_id, other["algo"]))
            ids = {"env_id": env_id, "algo": other["algo"], "config": other["config"], "baseline": baseline}
            row = {**ids, "baseline_config": base["config"].iloc[0], **result._asdict()}
            row["smallest_possible_p"] = stats.smallest_p_value(len(a), len(b)) if len(a) and len(b) else float("nan")
            rows.append(row)
    table = pd.DataFrame(rows)
    if len(table):
        table["mann_whitney_p_holm"] = stats.holm(table["mann_whitney_p"])
        table["welch_p_holm"] = stats.holm(table["welch_p"])
    return table


def reliability_ranking(groups: pd.DataFrame, best: pd.DataFrame) -> pd.DataFrame:
    """
    Per env, the algorithms at their best configuration ranked by final reward (IQM), reliability (share of seeds
    reaching the threshold, then lower std of the final evaluation) and speed (median T80; never improved: last).

    :param groups: From :func:`group_table`
    :param best: From :func:`best_configs`
    :return: One row per (env, algorithm) with ``rank_final``, ``rank_reliability``, ``rank_speed``
    """
    if best.empty:
        return best
    table = best.copy()
    table["reached_fraction"] = table["threshold_reached"] / table["n_ok"].clip(lower=1)
    parts = []
    for _, part in table.groupby("env_id", sort=True):
        part = part.copy()
        part["rank_final"] = part["eval_iqm"].rank(ascending=False, method="min", na_option="bottom").astype(int)
        order = np.lexsort((part["eval_std"].fillna(np.inf), -part["reached_fraction"].fillna(0)))  # stable
        part["rank_reliability"] = np.argsort(order) + 1
        part["rank_speed"] = part["t80_median"].rank(ascending=True, method="min", na_option="bottom").astype(int)
        parts.append(part)
    columns = "env_id algo config n_ok eval_iqm eval_iqm_low eval_iqm_high eval_mean eval_std eval_cv reached_fraction"
    ranks = ["t80_median", "rank_final", "rank_reliability", "rank_speed"]
    return pd.concat(parts, ignore_index=True)[[*columns.split(), *ranks]]


def normalized_aggregate(runs: pd.DataFrame, best: pd.DataFrame, n_resamples: int = 2000, seed: int = 0) -> pd.DataFrame:
    """
    Per algorithm: IQM of normalised final evaluation returns at the best configurations, stratified bootstrap over envs.

    :param runs: The runs table
    :param best: From :func:`best_configs`
    :param n_resamples: Bootstrap resamples
    :param seed: Bootstrap seed
    :return: One row per algorithm (envs without a reference score left out)
    """
    rows = []
    for algo, chosen in best.groupby("algo", sort=True):
        strata = [run_values(runs, algo, row.env_id, row.config_hash, "normalized_final_eval") for row in chosen.itertuples()]
        strata = [values[np.isfinite(values)] for values in strata if np.isfinite(values).any()]
        if not strata:
            continue
        rng = group_rng(seed, "aggregate", algo)
        point, (low, high) = stats.stratified_bootstrap_ci(strata, stats.iqm, n_resamples, rng=rng)
        rows.append({"algo": algo, "n_envs": len(strata), "normalized_iqm": point, "low": low, "high": high})
    return pd.DataFrame(rows)


def _fmt(value: float) -> str:
    if value is None or not math.isfinite(value):
        return "n/a"
    return f"{value:,.0f}" if abs(value) >= 100 else f"{value:.3g}"


def answers(ranking: pd.DataFrame, comparisons: pd.DataFrame) -> list[str]:
    """
    Per env: which algorithm has the best final reward, is most reliable, fastest, and whether the data tell them apart.

    :param ranking: From :func:`reliability_ranking`
    :param comparisons: From :func:`comparison_table`
    :return: One sentence block per env
    """
    lines = []
    for env_id, part in ranking.groupby("env_id", sort=True):
        final = part.sort_values("rank_final").iloc[0]
        reliable = part.sort_values("rank_reliability").iloc[0]
        fastest = part.sort_values("rank_speed").iloc[0]
        interval = (
            "no CI: one seed"
            if pd.isna(final["eval_iqm_low"])
            else f"95 % CI [{_fmt(final['eval_iqm_low'])}, {_fmt(final['eval_iqm_high'])}]"
        )
        text = (
            f"**{env_id}**: best final reward: {final['algo']} "
            f"(IQM {_fmt(final['eval_iqm'])}, {interval}, {final['config']}); "
            f"most reliable: {reliable['algo']} ({reliable['reached_fraction']:.0%} of seeds reached the threshold, "
            f"across-seed std {_fmt(reliable['eval_std'])}); "
            f"fastest: {fastest['algo']} (median T80 {_fmt(fastest['t80_median'])} steps)."
        )
        others = part[part["algo"] != final["algo"]]
        if (others["eval_iqm_high"] >= final["eval_iqm_low"]).any():
            text += " The IQM intervals overlap: at this seed count the final rewards are not clearly separated."
        rows = comparisons[comparisons["env_id"] == env_id] if len(comparisons) else comparisons
        if len(rows):
            significant = rows[rows["mann_whitney_p_holm"] < 0.05]
            floor = float(rows["smallest_possible_p"].min())
            names = ", ".join(significant["algo"]) if len(significant) else "none"
            against = rows["baseline"].iloc[0]
            text += f" Significant differences against {against} (Holm-adjusted Mann-Whitney p < 0.05): {names}"
            if floor * len(comparisons) >= 0.05:
                text += f" (with these seeds no p-value can go below {floor:.3g} before correction)"
            text += "."
        lines.append(text)
    return lines
