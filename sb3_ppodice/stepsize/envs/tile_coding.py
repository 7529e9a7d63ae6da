"""Tile-coding features for linear policies on low-dimensional Box observations."""

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces


class TileCodingWrapper(gym.ObservationWrapper):
    """
    Replace a bounded Box observation by binary tile-coding features: ``n_tilings`` offset grids with
    ``n_tiles`` tiles per dimension, one active tile per tiling (``n_tilings * n_tiles ** dims`` features).

    Tiling ``i`` is shifted by ``i / n_tilings`` of a tile width times ``(1, 3, 5, ...)`` per dimension (the
    asymmetric offsets recommended by Sutton & Barto, section 9.5.4). The tile width is
    ``range / (n_tiles - 1)``, so that every shifted grid still covers the whole range with exactly
    ``n_tiles`` tiles per dimension.

    :param env: Environment with a bounded Box observation space
    :param n_tilings: Number of tilings (default 16)
    :param n_tiles: Tiles per dimension (default 4)
    """

    def __init__(self, env: gym.Env, n_tilings: int = 16, n_tiles: int = 4) -> None:
        super().__init__(env)
        space = env.observation_space
        if not isinstance(space, spaces.Box) or not (np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))):
            raise ValueError(f"TileCodingWrapper needs a bounded Box observation space, got {space}")
        if n_tilings < 1 or n_tiles < 2:
            raise ValueError(f"n_tilings={n_tilings} must be >= 1 and n_tiles={n_tiles} must be >= 2")
        self.n_tilings, self.n_tiles = n_tilings, n_tiles
        self.low = space.low.astype(np.float64).ravel()
        self.width = (space.high.astype(np.float64).ravel() - self.low) / (n_tiles - 1)
        dims = self.low.size
        self._offsets = (np.arange(n_tilings)[:, None] / n_tilings) * (2 * np.arange(dims)[None, :] + 1) % 1.0
        self._strides = n_tiles ** np.arange(dims)
        self.n_features = n_tilings * n_tiles**dims
        self.observation_space = spaces.Box(0.0, 1.0, (self.n_features,), np.float32)

    def active_tiles(self, observation: Any) -> np.ndarray:
        """:return: Index of the active feature of each tiling"""
        x = (np.asarray(observation, dtype=np.float64).ravel() - self.low) / self.width  # in tile units
        idx = np.floor(x[None, :] + self._offsets).astype(np.int64)
        idx = np.clip(idx, 0, self.n_tiles - 1)
        return np.arange(self.n_tilings) * self.n_tiles**self.low.size + idx @ self._strides

    def observation(self, observation: Any) -> np.ndarray:
        features = np.zeros(self.n_features, dtype=np.float32)
        features[self.active_tiles(observation)] = 1.0
        return features
