"""
TwoGoal: the small two-goal world of the step-size / entropy-collapse study.

The unit square; the agent starts at ``(0.5, 0.1)``. A *near* goal at ``(0.1, 0.3)`` pays +1 and a *far* goal at
``(0.9, 0.9)`` pays +10; each is a disc of radius ``goal_radius`` (default 0.1: large enough that a random
policy finds the near goal now and then, small enough that reaching the far one takes deliberate motion).
Every step costs 0.01 (the step that enters a goal too). The episode terminates on entering a goal and is
truncated by the step limit (``max_episode_steps`` at registration, 200 by default).

* ``TwoGoalEnv`` (``sb3_ppodice/TwoGoal-v0``): actions in ``[-1, 1]^2`` (clipped) move the agent by up to
  ``step_size = 0.05`` per axis.
* ``TwoGoalDiscreteEnv`` (``sb3_ppodice/TwoGoalDiscrete-v0``): 9 actions, ``0`` no-op, ``1-4`` the cardinal
  moves (+x, -x, +y, -y), ``5-8`` the diagonals; each moves ``step_size`` per axis.

Positions are clipped to the square. The observation is the position (``float32``). The dynamics are
deterministic: ``reset(seed=...)`` only seeds ``np_random`` for API compatibility.
"""

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

START = (0.5, 0.1)
NEAR_GOAL = (0.1, 0.3)
FAR_GOAL = (0.9, 0.9)
NEAR_REWARD = 1.0
FAR_REWARD = 10.0
STEP_COST = 0.01

# Displacements (in units of step_size) of the discrete actions
DISCRETE_MOVES = np.array(
    [[0, 0], [1, 0], [-1, 0], [0, 1], [0, -1], [1, 1], [1, -1], [-1, 1], [-1, -1]],
    dtype=np.float64,
)


class TwoGoalEnv(gym.Env):
    """
    Continuous TwoGoal.

    :param goal_radius: Radius of both goal discs, in (0, 0.5)
    :param step_size: Largest displacement per axis and step, > 0
    :param step_cost: Cost paid every step, >= 0
    """

    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 20}  # noqa: RUF012

    def __init__(
        self,
        goal_radius: float = 0.1,
        step_size: float = 0.05,
        step_cost: float = STEP_COST,
        render_mode: str | None = None,
    ) -> None:
        if not 0 < goal_radius < 0.5:
            raise ValueError(f"goal_radius={goal_radius!r} must be in (0, 0.5)")
        if not step_size > 0:
            raise ValueError(f"step_size={step_size!r} must be > 0")
        if not step_cost >= 0:
            raise ValueError(f"step_cost={step_cost!r} must be >= 0")
        self.goal_radius = float(goal_radius)
        self.step_size = float(step_size)
        self.step_cost = float(step_cost)
        self.render_mode = render_mode
        self.observation_space = spaces.Box(0.0, 1.0, (2,), np.float32)
        self.action_space: spaces.Space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self._pos = np.array(START, dtype=np.float64)

    def _displacement(self, action: Any) -> np.ndarray:
        return self.step_size * np.clip(np.asarray(action, dtype=np.float64).reshape(2), -1.0, 1.0)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self._pos = np.array(START, dtype=np.float64)
        return self._pos.astype(np.float32), {}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        self._pos = np.clip(self._pos + self._displacement(action), 0.0, 1.0)
        reward = -self.step_cost
        info: dict[str, Any] = {}
        terminated = False
        for name, center, bonus in (("far", FAR_GOAL, FAR_REWARD), ("near", NEAR_GOAL, NEAR_REWARD)):
            if np.linalg.norm(self._pos - np.asarray(center)) <= self.goal_radius:
                reward += bonus
                terminated = True
                info["goal"] = name
                break
        return self._pos.astype(np.float32), float(reward), terminated, False, info

    def render(self) -> np.ndarray:
        """A 64 x 64 RGB picture: goals in green (far) and blue (near), the agent in red."""
        size = 64
        ys, xs = np.mgrid[0:size, 0:size]
        points = np.stack([(xs + 0.5) / size, 1.0 - (ys + 0.5) / size], axis=-1)
        image = np.full((size, size, 3), 255, dtype=np.uint8)
        for center, color in ((FAR_GOAL, (0, 160, 0)), (NEAR_GOAL, (0, 0, 200))):
            image[np.linalg.norm(points - np.asarray(center), axis=-1) <= self.goal_radius] = color
        image[np.linalg.norm(points - self._pos, axis=-1) <= 0.03] = (220, 0, 0)
        return image


class TwoGoalDiscreteEnv(TwoGoalEnv):
    """Discrete TwoGoal: 9 actions (no-op, 4 cardinal, 4 diagonal moves). Same parameters as :class:`TwoGoalEnv`."""

    def __init__(
        self,
        goal_radius: float = 0.1,
        step_size: float = 0.05,
        step_cost: float = STEP_COST,
        render_mode: str | None = None,
    ) -> None:
        super().__init__(goal_radius, step_size, step_cost, render_mode)
        self.action_space = spaces.Discrete(len(DISCRETE_MOVES))

    def _displacement(self, action: Any) -> np.ndarray:
        return self.step_size * DISCRETE_MOVES[int(action)]
