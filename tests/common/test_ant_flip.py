"""AntFlipTermination ends an upside-down Ant's episode and leaves an upright one alone."""

import gymnasium as gym
import numpy as np
import pytest

from sb3_ppodice.common.wrappers import AntFlipTermination, torso_up_z


def test_up_axis_from_quaternion():
    assert torso_up_z(np.array([1.0, 0, 0, 0])) == pytest.approx(1.0)
    assert torso_up_z(np.array([0.0, 1.0, 0, 0])) == pytest.approx(-1.0)  # 180 degrees about x
    assert torso_up_z(np.array([np.cos(np.pi / 4), np.sin(np.pi / 4), 0, 0])) == pytest.approx(0.0, abs=1e-12)


def _ant(quaternion):
    env = AntFlipTermination(gym.make("Ant-v5"))
    env.reset(seed=0)
    ant = env.unwrapped
    qpos, qvel = ant.data.qpos.copy(), ant.data.qvel.copy()
    qpos[3:7] = quaternion
    qpos[2] = 0.75  # healthy torso height, so only the flip can end the episode
    ant.set_state(qpos, np.zeros_like(qvel))
    return env


def test_upside_down_ant_terminates():
    env = _ant([0.0, 1.0, 0.0, 0.0])
    _, _, terminated, truncated, info = env.step(np.zeros(env.action_space.shape))
    assert terminated and not truncated and info["flipped"]


def test_upright_ant_does_not():
    env = _ant([1.0, 0.0, 0.0, 0.0])
    for _ in range(5):
        _, _, terminated, _, info = env.step(np.zeros(env.action_space.shape))
        assert not terminated and not info["flipped"]
    # the stock env alone would let the flipped ant go on: the wrapper is what ends it
    stock = gym.make("Ant-v5")
    stock.reset(seed=0)
    qpos = stock.unwrapped.data.qpos.copy()
    qpos[3:7], qpos[2] = [0.0, 1.0, 0.0, 0.0], 0.75
    stock.unwrapped.set_state(qpos, np.zeros_like(stock.unwrapped.data.qvel))
    assert not stock.step(np.zeros(stock.action_space.shape))[2]
