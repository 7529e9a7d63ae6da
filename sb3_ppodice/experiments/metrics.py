"""
Per-run metrics over curves ``(timesteps, values)``: Monitor episodes (end timestep, return; all envs merged, in time
order) or evaluations (timestep, mean deterministic return). Definitions are in ``docs/experiments.md``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "REFERENCE_SCORES",
    "THRESHOLDS",
    "Censored",
    "area_under_curve",
    "curve_on_grid",
    "final_eval_return",
    "final_train_reward",
    "moving_average",
    "normalized_score",
    "smoothness",
    "t80",
    "time_to_threshold",
]

#: Per-env (random, reference) returns for normalised scores ``(x - random) / (reference - random)``. random: mean return
#: of uniformly random actions (gymnasium 1.4, episodes seeded 0..99 (30 for HalfCheetah, Walker2d, Ant), measured for
#: this table); reference: the stated source. No MuJoCo reference is a v5 number (v4 and v5 differ): they only set a scale.
REFERENCE_SCORES: dict[str, tuple[float, float]] = {
    "CartPole-v1": (23.7, 500.0),  # reference: maximum return (episode cap)
    "Acrobot-v1": (-497.1, -100.0),  # reference: gymnasium's reward_threshold
    "MountainCar-v0": (-200.0, -110.0),  # reference: gymnasium's "solved" threshold
    "Pendulum-v1": (-1207.6, -150.0),  # reference: approximately what tuned SAC/TD3 reach (not verified here)
    "MountainCarContinuous-v0": (-33.3, 90.0),  # reference: gymnasium's reward_threshold
    "LunarLanderContinuous-v3": (-212.7, 200.0),  # reference: the "solved" threshold
    "BipedalWalker-v3": (-102.8, 300.0),  # reference: the "solved" threshold
    "HalfCheetah-v5": (-273.6, 9656.0),  # reference: rl-zoo3 TD3 HalfCheetah-v3 (1M), scale only
    "Hopper-v5": (16.7, 3606.0),  # reference: rl-zoo3 TD3 Hopper-v3 (1M), scale only
    "Walker2d-v5": (1.3, 4718.0),  # reference: rl-zoo3 TD3 Walker2d-v3 (1M), scale only
    "Ant-v5": (-19.4, 5813.0),  # reference: rl-zoo3 TD3 Ant-v3 (1M), scale only
}

#: Per-env return thresholds for "time to threshold" (a spec's ``thresholds`` overrides them).
THRESHOLDS: dict[str, float] = {
    "CartPole-v1": 475.0,  # gymnasium's reward_threshold
    "Acrobot-v1": -100.0,  # gymnasium's reward_threshold
    "MountainCar-v0": -110.0,  # gymnasium's reward_threshold
    "Pendulum-v1": -200.0,  # a common "solved" level (no gymnasium threshold)
    "MountainCarContinuous-v0": 90.0,  # gymnasium's reward_threshold
    "LunarLanderContinuous-v3": 200.0,  # gymnasium's reward_threshold
    "BipedalWalker-v3": 300.0,  # gymnasium's reward_threshold
    "HalfCheetah-v5": 3000.0,  # the study's common level for PPO and TD3 at 1M steps
    "Hopper-v5": 2000.0,  # the study's common level
    "Walker2d-v5": 2000.0,
    "Ant-v5": 2000.0,
}


class Censored(NamedTuple):
    """
    A time-to-event value.

    :param time: The event's timestep if ``observed``, else the end of observation
    :param observed: Whether the event happened
    """

    time: float
    observed: bool


def _as_curve(timesteps: ArrayLike, values: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    x = np.asarray(timesteps, dtype=np.float64)
    y = np.asarray(values, dtype=np.float64)
    if x.shape != y.shape or x.ndim != 1:
        raise ValueError(f"timesteps and values must be 1-d arrays of the same length, got {x.shape} and {y.shape}")
    if x.size > 1 and np.any(np.diff(x) < 0):
        raise ValueError("timesteps must be non-decreasing")
    return x, y


def moving_average(values: ArrayLike, window: int) -> NDArray[np.float64]:
    """
    Trailing moving average (shorter windows at the start).

    :param values: 1-d array
    :param window: Window length (>= 1)
    :return: Same length as ``values``
    """
    if window < 1:
        raise ValueError(f"window={window}: must be >= 1")
    y = np.asarray(values, dtype=np.float64)
    cumsum = np.concatenate([[0.0], np.cumsum(y)])
    index = np.arange(1, y.size + 1)
    lower = np.maximum(0, index - window)
    return (cumsum[index] - cumsum[lower]) / (index - lower)


def final_train_reward(returns: ArrayLike, last: int = 10) -> float:
    """
    :param returns: Training episode returns in order
    :param last: Episodes averaged
    :return: Mean of the last ``last`` episodes (NaN without episodes)
    """
    y = np.asarray(returns, dtype=np.float64)
    return float(np.mean(y[-last:])) if y.size else float("nan")


def final_eval_return(eval_means: ArrayLike) -> float:
    """
    :param eval_means: Mean return of each evaluation, in order
    :return: The last evaluation's mean (NaN without evaluations)
    """
    y = np.asarray(eval_means, dtype=np.float64)
    return float(y[-1]) if y.size else float("nan")


def t80(timesteps: ArrayLike, values: ArrayLike, window: int = 10, fraction: float = 0.8) -> float:
    """
    First timestep at which the trailing mean reaches ``initial + fraction * (final - initial)`` (initial, final:
    means of the first and last ``window`` points).

    :param timesteps: Timestep of each point
    :param values: Return of each point
    :param window: Smoothing window (points)
    :param fraction: 0.8 for T80
    :return: The timestep, or NaN if the run did not improve (final <= initial) or has no points
    """
    x, y = _as_curve(timesteps, values)
    if y.size == 0:
        return float("nan")
    initial = float(np.mean(y[:window]))
    final = float(np.mean(y[-window:]))
    if not final > initial:
        return float("nan")
    hits = np.flatnonzero(moving_average(y, window) >= initial + fraction * (final - initial))
    return float(x[hits[0]]) if hits.size else float("nan")


def time_to_threshold(
    timesteps: ArrayLike, values: ArrayLike, threshold: float, window: int = 10, horizon: float | None = None
) -> Censored:
    """
    First timestep at which the trailing mean reaches ``threshold``, censored at ``horizon`` if it never does.

    :param timesteps: Timestep of each point
    :param values: Return of each point
    :param threshold: Return to reach
    :param window: Smoothing window (points)
    :param horizon: End of observation (the run's n_timesteps; default: the last timestep)
    :return: :class:`Censored`
    """
    x, y = _as_curve(timesteps, values)
    end = float(horizon if horizon is not None else (x[-1] if x.size else np.nan))
    hits = np.flatnonzero(moving_average(y, window) >= threshold)
    return Censored(float(x[hits[0]]), True) if hits.size else Censored(end, False)


def smoothness(timesteps: ArrayLike, values: ArrayLike) -> tuple[float, float]:
    """
    Std (ddof=1) of the returns in the second half (timestep >= half the last), raw and around a least-squares
    line (ddof=2); lower is smoother.

    :param timesteps: Timestep of each point
    :param values: Return of each point
    :return: ``(std, detrended std)``; NaN with fewer than 3 points in the second half
    """
    x, y = _as_curve(timesteps, values)
    mask = x >= (x[-1] / 2.0 if x.size else 0.0)
    xs, ys = x[mask], y[mask]
    if ys.size < 3:
        return float("nan"), float("nan")
    std = float(np.std(ys, ddof=1))
    if np.ptp(xs) == 0:
        return std, std
    slope, intercept = np.polyfit(xs, ys, 1)
    return std, float(np.std(ys - (slope * xs + intercept), ddof=2))


def area_under_curve(timesteps: ArrayLike, values: ArrayLike, normalize: bool = True) -> float:
    """
    Trapezoidal area under the curve.

    :param timesteps: Timestep of each point
    :param values: Return of each point
    :param normalize: Divide by ``timesteps[-1] - timesteps[0]`` (the time-averaged return)
    :return: The area (NaN with fewer than 2 distinct timesteps)
    """
    x, y = _as_curve(timesteps, values)
    if x.size < 2 or x[-1] == x[0]:
        return float("nan")
    area = float(np.sum((y[1:] + y[:-1]) * np.diff(x)) / 2.0)
    return area / float(x[-1] - x[0]) if normalize else area


def normalized_score(
    value: float | ArrayLike, env_id: str, table: dict[str, tuple[float, float]] | None = None
) -> NDArray[np.float64] | float:
    """
    :param value: Return(s)
    :param env_id: Env id
    :param table: Env id -> (random, reference); default :data:`REFERENCE_SCORES`
    :return: ``(value - random) / (reference - random)``, NaN for an env not in the table
    """
    random_score, reference = (table or REFERENCE_SCORES).get(env_id, (np.nan, np.nan))
    result = (np.asarray(value, dtype=np.float64) - random_score) / (reference - random_score)
    return float(result) if np.ndim(result) == 0 else result


def curve_on_grid(timesteps: ArrayLike, values: ArrayLike, grid: ArrayLike) -> NDArray[np.float64]:
    """
    A curve linearly interpolated onto a common timestep grid.

    :param timesteps: Timestep of each point
    :param values: Value of each point
    :param grid: The common grid
    :return: Values on the grid (NaN outside the curve's range)
    """
    x, y = _as_curve(timesteps, values)
    g = np.asarray(grid, dtype=np.float64)
    if x.size == 0:
        return np.full(g.shape, np.nan)
    out = np.interp(g, x, y)
    out[(g < x[0]) | (g > x[-1])] = np.nan
    return out
