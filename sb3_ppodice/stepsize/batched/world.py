"""
The two-goal world vectorised over agents x episodes, exactly the dynamics of
:class:`~sb3_ppodice.stepsize.envs.two_goal.TwoGoalEnv` / :class:`~sb3_ppodice.stepsize.envs.two_goal.TwoGoalDiscreteEnv`
under gymnasium's ``TimeLimit``, and the features of :class:`~sb3_ppodice.stepsize.envs.tile_coding.TileCodingWrapper`.

Positions are float64 like the gym env's; the policy sees them as float32 (the gym observation), and the tile
coding reads that float32 observation, as the wrapper does.
"""

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch as th

from sb3_ppodice.stepsize.envs import TWO_GOAL_MAX_STEPS
from sb3_ppodice.stepsize.envs.two_goal import DISCRETE_MOVES, FAR_GOAL, FAR_REWARD, NEAR_GOAL, NEAR_REWARD, START, STEP_COST

__all__ = ["StepResult", "TileCoder", "TwoGoalWorld"]


@dataclass
class StepResult:
    """
    One step of a batch of episodes.

    :param position: New positions, float64, shape ``(..., 2)``
    :param reward: Rewards, float64, shape ``(...)``
    :param terminated: Entered a goal, shape ``(...)``
    :param far: Entered the far goal, shape ``(...)``
    """

    position: th.Tensor
    reward: th.Tensor
    terminated: th.Tensor
    far: th.Tensor


class TwoGoalWorld:
    """
    Batched two-goal dynamics.

    :param discrete: 9 discrete moves (:class:`TwoGoalDiscreteEnv`) instead of actions in ``[-1, 1]^2``
    :param goal_radius: Radius of both goals (the env's default 0.1)
    :param step_size: Largest displacement per axis and step (0.05)
    :param step_cost: Cost of every step (0.01)
    :param max_steps: Step limit of an episode (the registered ``max_episode_steps``, 200)
    """

    def __init__(
        self,
        discrete: bool,
        goal_radius: float = 0.1,
        step_size: float = 0.05,
        step_cost: float = STEP_COST,
        max_steps: int = TWO_GOAL_MAX_STEPS,
    ) -> None:
        self.discrete = discrete
        self.goal_radius = float(goal_radius)
        self.step_size = float(step_size)
        self.step_cost = float(step_cost)
        self.max_steps = int(max_steps)
        self._moves = th.as_tensor(DISCRETE_MOVES, dtype=th.float64)
        self._goals = [
            (th.tensor(FAR_GOAL, dtype=th.float64), FAR_REWARD, True),
            (th.tensor(NEAR_GOAL, dtype=th.float64), NEAR_REWARD, False),
        ]

    def reset(self, shape: tuple[int, ...]) -> th.Tensor:
        """:return: Start positions, float64, shape ``(*shape, 2)``"""
        return th.tensor(START, dtype=th.float64).expand(*shape, 2).clone()

    def step(self, position: th.Tensor, action: th.Tensor) -> StepResult:
        """
        :param position: Positions, float64, ``(..., 2)``
        :param action: Discrete: move indices ``(...)``; continuous: actions ``(..., 2)`` (clipped to ``[-1, 1]``)
        :return: The step's outcome
        """
        if self.discrete:
            displacement = self.step_size * self._moves[action]
        else:
            displacement = self.step_size * action.to(th.float64).clamp(-1.0, 1.0)
        new = (position + displacement).clamp(0.0, 1.0)
        reward = th.full(new.shape[:-1], -self.step_cost, dtype=th.float64)
        terminated = th.zeros(new.shape[:-1], dtype=th.bool)
        far = th.zeros_like(terminated)
        for center, bonus, is_far in self._goals:
            diff = new - center
            inside = ~terminated & (th.sqrt(diff[..., 0] * diff[..., 0] + diff[..., 1] * diff[..., 1]) <= self.goal_radius)
            reward = th.where(inside, reward + bonus, reward)
            if is_far:
                far = inside
            terminated = terminated | inside
        return StepResult(new, reward, terminated, far)


def _first_at_least(function: Any, level: int) -> float:
    """Smallest float32 ``v`` in ``[0, 1]`` with ``function(v) >= level`` (``inf`` if none), by bisection on the bits."""
    one = int(np.float32(1.0).view(np.int32))
    if function(np.float32(1.0)) < level:
        return math.inf
    low, high = 0, one  # function(bits(high)) >= level
    if function(np.float32(0.0)) >= level:
        return 0.0
    while high - low > 1:
        middle = (low + high) // 2
        if function(np.int32(middle).view(np.float32)) >= level:
            high = middle
        else:
            low = middle
    return float(np.int32(high).view(np.float32))


def _tile_index(width: float, offset: float, n_tiles: int) -> Any:
    """Tile index along one dimension of one tiling: exactly ``TileCodingWrapper.active_tiles`` on ``[0, 1]``."""

    def index(value: Any) -> int:
        return min(n_tiles - 1, max(0, int(np.floor((np.float64(value) - 0.0) / width + offset))))

    return index


class TileCoder:
    """
    Batched :class:`~sb3_ppodice.stepsize.envs.tile_coding.TileCodingWrapper` on the unit square: the indices of
    the active features (one per tiling).

    Along each dimension every tiling's tile index is a step function of the float32 observation; its steps, found
    once by bisection over float32 values with the wrapper's own float64 formula, cut ``[0, 1]`` into at most
    ``n_tilings * (n_tiles - 1) + 1`` intervals. A position's *cell* is its pair of intervals, and a lookup table
    gives each cell's active features: exactly the wrapper's features, at the cost of two sorted searches.

    :param n_tilings: Number of tilings (16)
    :param n_tiles: Tiles per dimension (4)
    """

    def __init__(self, n_tilings: int = 16, n_tiles: int = 4) -> None:
        if n_tilings < 1 or n_tiles < 2:
            raise ValueError(f"n_tilings={n_tilings} must be >= 1 and n_tiles={n_tiles} must be >= 2")
        self.n_tilings, self.n_tiles = n_tilings, n_tiles
        dims = 2
        width = 1.0 / (n_tiles - 1)  # the wrapper's (high - low) / (n_tiles - 1) on [0, 1]
        offsets = (np.arange(n_tilings)[:, None] / n_tilings) * (2 * np.arange(dims)[None, :] + 1) % 1.0
        self.n_features = n_tilings * n_tiles**dims
        edges, patterns = [], []
        for dim in range(dims):
            steps = np.array(
                [
                    [_first_at_least(_tile_index(width, offsets[k, dim], n_tiles), level) for level in range(1, n_tiles)]
                    for k in range(n_tilings)
                ]
            )  # (tilings, n_tiles - 1): where tiling k's index reaches each level
            cuts = np.unique(steps[np.isfinite(steps) & (steps > 0)])
            starts = np.concatenate([[0.0], cuts])  # each interval's smallest value
            patterns.append((steps[None, :, :] <= starts[:, None, None]).sum(axis=2))  # (intervals, tilings)
            edges.append(th.as_tensor(cuts, dtype=th.float32))
        self.edges = edges  # per dimension: where some tiling changes tile (float32, sorted)
        self._n_y = len(patterns[1])
        base = np.arange(n_tilings) * n_tiles**dims
        table = base[None, None, :] + patterns[0][:, None, :] + n_tiles * patterns[1][None, :, :]
        self._table = th.as_tensor(table.reshape(-1, n_tilings), dtype=th.int64)
        self.n_cells = len(self._table)

    def cells(self, observation: th.Tensor) -> th.Tensor:
        """
        :param observation: float32 observations in ``[0, 1]^2`` (the gym env's), shape ``(..., 2)``
        :return: Cell ids, int64, shape ``(...)``
        """
        obs = observation.to(th.float32)
        ix = th.searchsorted(self.edges[0], obs[..., 0].contiguous(), right=True)
        iy = th.searchsorted(self.edges[1], obs[..., 1].contiguous(), right=True)
        return ix * self._n_y + iy

    def tiles(self, cells: th.Tensor) -> th.Tensor:
        """:return: The active feature of each tiling for each cell, int64, shape ``(*cells.shape, n_tilings)``"""
        return self._table[cells]

    def active(self, observation: th.Tensor) -> th.Tensor:
        """
        :param observation: float32 observations (the gym env's), shape ``(..., 2)``
        :return: Active feature indices, int64, shape ``(..., n_tilings)``
        """
        return self.tiles(self.cells(observation))
