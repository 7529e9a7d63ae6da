"""
:class:`StopTrainingOnRewardLowerBound`: stops when ``mean(G) - 3 std(G) / sqrt(n) >= threshold`` over the last
``n`` episode returns (the step-size study's rule); :class:`StopTrainingOnMaxIterations`: stops after a number of
policy updates (rollouts).
"""

import math
from collections import deque
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from sb3_ppodice.common.callbacks.rows import CsvPath, CsvRows
from sb3_ppodice.common.ranges import REAL, Range, check_number

__all__ = ["StopTrainingOnMaxIterations", "StopTrainingOnRewardLowerBound", "reward_lower_bound"]


# ------------------------------------------------------------------------------------------------
# Reward lower bound
# ------------------------------------------------------------------------------------------------
def reward_lower_bound(returns: Iterable[float], n_std: float = 3.0) -> float:
    """
    ``mean(G) - n_std * std(G, ddof=1) / sqrt(n)``: the stopping statistic of the step-size study.

    :param returns: Episode returns, n >= 2
    :param n_std: Number of standard errors below the mean
    :return: The lower bound
    """
    values = np.asarray(list(returns), dtype=np.float64)
    if values.size < 2:
        raise ValueError(f"need at least 2 returns, got {values.size}")
    return float(values.mean() - n_std * values.std(ddof=1) / math.sqrt(values.size))


class StopTrainingOnRewardLowerBound(BaseCallback):
    """
    Stop training once ``mean(G) - 3 std(G, ddof=1) / sqrt(n) >= threshold`` over the last ``n_episodes``
    episode returns G, in the order episodes end (ties across envs by env index). The rule is checked
    after each episode; the timestep and iteration at which it was first met are kept in
    ``threshold_timestep`` / ``threshold_iteration`` (and logged as ``diagnostics/threshold_timestep``
    and ``diagnostics/threshold_iteration``), for "iterations to threshold" plots.

    Returns are read at each ``on_step`` from the episodes that end at this very step,
    ``self.locals["infos"][i]["episode"]`` (written by SB3's ``Monitor`` / ``VecMonitor``; the same
    records SB3 copies into ``model.ep_info_buffer`` just after ``on_step``), taken in env-index order.
    When the rule is met, ``on_step`` returns False at once: training stops exactly at the environment
    step where the threshold was reached, before any further ``train()`` (even when that step is the
    last of a rollout). ``threshold_timestep`` is ``num_timesteps`` at that step (all envs' steps
    counted, as SB3 does), and ``threshold_iteration`` the number of the rollout during which it happened
    (SB3's ``time/iterations`` on-policy, counted from 1; off-policy, the number of ``collect_rollouts``
    calls). Once the rule has been met, every later ``on_step`` returns False (a further ``learn()`` call
    of the same run stops at its first step).

    Reuse. A fresh run (``reset_num_timesteps=True``, ``num_timesteps == 0`` at ``_on_training_start``)
    starts over: the returns, the iteration count, ``reached``, ``lower_bound`` and the threshold
    timestep and iteration are reset. A continued run (``reset_num_timesteps=False``) keeps them: the last
    ``n_episodes`` returns span the ``learn()`` calls, and a run that reached the threshold stops at once.

    :param threshold: Return threshold
    :param n_episodes: Number of most recent episodes, >= 2
    :param csv_path: Append one row per finished episode to this CSV file; ``"auto"``:
        ``reward_lower_bound.csv`` in the logger's folder (see :class:`PolicyDiagnosticsCallback`); None:
        no CSV
    :param verbose: Verbosity level: 0 no output, 1 a line when the threshold is reached
    """

    def __init__(self, threshold: float, n_episodes: int = 100, csv_path: CsvPath = None, verbose: int = 0) -> None:
        check_number("threshold", threshold, REAL)
        check_number("n_episodes", n_episodes, Range(2, integer=True))
        super().__init__(verbose=verbose)
        self.threshold = float(threshold)
        self.n_episodes = int(n_episodes)
        self.returns: deque[float] = deque(maxlen=self.n_episodes)
        self._csv = CsvRows(
            csv_path,
            ["timesteps", "iteration", "episode_return", "n_returns", "mean", "std", "lower_bound", "reached"],
            "reward_lower_bound.csv",
        )
        self._reset_run()

    def _reset_run(self) -> None:
        self.returns.clear()
        self.lower_bound = float("nan")
        self.reached = False
        self.threshold_timestep: int | None = None
        self.threshold_iteration: int | None = None
        self._iteration = 0

    def _init_callback(self) -> None:
        self._csv.open(self.logger.get_dir())

    def _on_training_start(self) -> None:
        if self.model.num_timesteps == 0:  # a fresh run (reset_num_timesteps=True)
            self._reset_run()

    def _on_rollout_start(self) -> None:
        self._iteration += 1

    def _on_step(self) -> bool:
        if not self.reached:
            infos: Sequence[dict[str, Any]] = self.locals.get("infos", ())
            new = [info["episode"] for info in infos if isinstance(info.get("episode"), Mapping)]
            self._consume(new, self.num_timesteps)
            if self.reached:
                self._csv.flush()
        return not self.reached

    def _on_rollout_end(self) -> None:
        self._csv.flush()

    def _on_training_end(self) -> None:
        self._csv.flush()

    def _consume(self, episodes: Sequence[Mapping[str, Any]], timestep: int) -> None:
        """Add the returns of ``episodes`` (in this order) and apply the rule after each one."""
        for episode in episodes:
            if self.reached:  # later episodes of the stopping step are not used
                break
            self.returns.append(float(episode["r"]))
            n = len(self.returns)
            mean = float(np.mean(self.returns))
            std = float(np.std(self.returns, ddof=1)) if n >= 2 else float("nan")
            if n == self.n_episodes:
                self.lower_bound = reward_lower_bound(self.returns)
                if self.lower_bound >= self.threshold:
                    self.reached = True
                    self.threshold_timestep, self.threshold_iteration = timestep, self._iteration
                    self.logger.record("diagnostics/threshold_timestep", timestep)
                    self.logger.record("diagnostics/threshold_iteration", self._iteration)
                    if self.verbose >= 1:
                        print(
                            f"Return lower bound {self.lower_bound:.4g} >= {self.threshold} at timestep {timestep} "
                            f"(iteration {self._iteration}): stopping training"
                        )
            self._csv.add(
                {
                    "timesteps": timestep,
                    "iteration": self._iteration,
                    "episode_return": episode["r"],
                    "n_returns": n,
                    "mean": mean,
                    "std": std,
                    "lower_bound": self.lower_bound if n == self.n_episodes else None,
                    "reached": int(self.reached),
                }
            )
        if episodes and not math.isnan(self.lower_bound):
            self.logger.record("diagnostics/return_lower_bound", self.lower_bound)


class StopTrainingOnMaxIterations(BaseCallback):
    """
    Stop an on-policy algorithm after ``max_iterations`` rollouts, and so after at most ``max_iterations`` policy
    updates: training ends at the first environment step of rollout ``max_iterations + 1`` (as SB3's
    ``StopTrainingOnMaxEpisodes`` ends at an episode count).

    :param max_iterations: Rollouts (iterations) to collect, >= 1
    :param verbose: Verbosity level
    """

    def __init__(self, max_iterations: int, verbose: int = 0) -> None:
        check_number("max_iterations", max_iterations, Range(1, integer=True))
        super().__init__(verbose=verbose)
        self.max_iterations = int(max_iterations)
        #: Rollouts started and completed so far (completed: the iterations whose update ran or will run)
        self.started = 0
        self.completed = 0

    def _on_rollout_start(self) -> None:
        self.started += 1

    def _on_rollout_end(self) -> None:
        self.completed += 1

    def _on_step(self) -> bool:
        return self.started <= self.max_iterations
