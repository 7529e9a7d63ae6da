"""A small image env for the tests of image observations (random frames, no ALE needed)."""

import gymnasium as gym
import numpy as np
from gymnasium import spaces

#: 36 x 36 RGB: the smallest frame SB3's NatureCNN takes
IMAGE = spaces.Box(0, 255, (36, 36, 3), np.uint8)


class ImageEnv(gym.Env):
    """Random 36 x 36 RGB frames, two actions (or ``action_space``), episodes of 16 steps, reward the action's sum."""

    observation_space = IMAGE

    def __init__(self, action_space: spaces.Space | None = None) -> None:
        self.action_space = action_space if action_space is not None else spaces.Discrete(2)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self.t = 0
        return self.observation_space.sample(), {}

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict]:
        self.t += 1
        return self.observation_space.sample(), float(np.sum(action)), False, self.t >= 16, {}
