"""
The two-goal world vectorised over agents x episodes, exactly the dynamics of
:class:`~sb3_ppodice.common.envs.two_goal.TwoGoalEnv` / :class:`~sb3_ppodice.common.envs.two_goal.TwoGoalDiscreteEnv`
under gymnasium's ``TimeLimit``, and the features of :class:`~sb3_ppodice.common.envs.tile_coding.TileCodingWrapper`.

Positions are float64 like the gym env's; the policy sees them as float32 (the gym observation), and the tile
coding reads that float32 observation, as the wrapper does.
"""

from dataclasses import dataclass

import numpy as np
import torch as th

from sb3_ppodice.common.envs import TWO_GOAL_MAX_STEPS
from sb3_ppodice.common.envs.two_goal import DISCRETE_MOVES, FAR_GOAL, FAR_REWARD, NEAR_GOAL, NEAR_REWARD, START, STEP_COST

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


class TileCoder:
    """
    Batched :class:`~sb3_ppodice.common.envs.tile_coding.TileCodingWrapper` on the unit square: the indices of
    the active features (one per tiling).

    :param n_tilings: Number of tilings (16)
    :param n_tiles: Tiles per dimension (4)
    """

    def __init__(self, n_tilings: int = 16, n_tiles: int = 4) -> None:
        if n_tilings < 1 or n_tiles < 2:
            raise ValueError(f"n_tilings={n_tilings} must be >= 1 and n_tiles={n_tiles} must be >= 2")
        self.n_tilings, self.n_tiles = n_tilings, n_tiles
        dims = 2
        self.width = 1.0 / (n_tiles - 1)
        offsets = (np.arange(n_tilings)[:, None] / n_tilings) * (2 * np.arange(dims)[None, :] + 1) % 1.0
        self._offsets = th.as_tensor(offsets, dtype=th.float64)  # (tilings, 2)
        self._base_float = th.arange(n_tilings, dtype=th.float64) * n_tiles**dims
        self.n_features = n_tilings * n_tiles**dims

    def active(self, observation: th.Tensor) -> th.Tensor:
        """
        :param observation: float32 observations (the gym env's), shape ``(..., 2)``
        :return: Active feature indices, int64, shape ``(..., n_tilings)``
        """
        x = observation.to(th.float64) / self.width
        top = float(self.n_tiles - 1)
        ix = th.floor(x[..., 0:1] + self._offsets[:, 0]).clamp_(0.0, top)
        iy = th.floor(x[..., 1:2] + self._offsets[:, 1]).clamp_(0.0, top)
        return ix.add_(iy, alpha=self.n_tiles).add_(self._base_float).to(th.int64)
