"""End MuJoCo Ant episodes when the torso is upside-down."""

from typing import Any

import gymnasium as gym
import numpy as np


def torso_up_z(quaternion: np.ndarray) -> float:
    """
    World z component of the torso's up axis, from its orientation quaternion ``(w, x, y, z)``.

    It is the ``(2, 2)`` entry of the rotation matrix, ``1 - 2 (x^2 + y^2)``: 1 upright, 0 on its side, -1 upside-down.
    """
    _, x, y, _ = np.asarray(quaternion, dtype=np.float64) / np.linalg.norm(quaternion)
    return float(1.0 - 2.0 * (x * x + y * y))


class AntFlipTermination(gym.Wrapper):
    """
    Also terminate an Ant episode when the torso's up axis points below the horizon.

    The stock Ant-v5 health check only bounds the torso height, so a flipped Ant can lie on its back for the rest
    of the episode and waste compute. This changes what Ant-v5 returns mean: it is opt-in, and a run that uses it
    should record it in its config (as the zoo's ``env_wrapper`` key does). ``info["flipped"]`` marks those
    terminations.

    :param env: A MuJoCo env whose ``qpos[3:7]`` is the torso quaternion (Ant-v5)
    :param min_up_z: Terminate when the up axis' world z component falls below this (default 0: below the horizon)
    """

    def __init__(self, env: gym.Env, min_up_z: float = 0.0) -> None:
        super().__init__(env)
        if not -1.0 <= min_up_z < 1.0:
            raise ValueError(f"min_up_z={min_up_z!r} must be in [-1, 1)")
        if not hasattr(env.unwrapped, "data"):
            raise ValueError(f"AntFlipTermination needs a MuJoCo env, got {env}")
        self.min_up_z = float(min_up_z)

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        flipped = torso_up_z(self.env.unwrapped.data.qpos[3:7]) < self.min_up_z  # type: ignore[attr-defined]
        info["flipped"] = bool(flipped)
        return obs, reward, bool(terminated or flipped), bool(truncated and not flipped), info
