"""The TwoGoal world: hand-computed optimal straight-line returns, episode ends, the 9 discrete moves."""

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import sb3_ppodice  # noqa: F401  (registers the envs)
from sb3_ppodice.stepsize.envs import TileCodingWrapper
from sb3_ppodice.stepsize.envs.two_goal import FAR_GOAL, NEAR_GOAL, START, TwoGoalDiscreteEnv, TwoGoalEnv


def _straight_line_return(goal, bonus, radius=0.1, step=0.05, cost=0.01):
    """By hand: full speed along the straight line, limited by the larger axis; steps until inside the disc."""
    delta = np.subtract(goal, START)
    dist = float(np.linalg.norm(delta))
    per_step = step * dist / float(np.max(np.abs(delta)))  # distance covered per step along the line
    n = math.ceil((dist - radius) / per_step - 1e-12)
    return bonus - cost * n, n


@pytest.mark.parametrize("goal, bonus, name", [(NEAR_GOAL, 1.0, "near"), (FAR_GOAL, 10.0, "far")])
def test_straight_line_return_matches_hand_computation(goal, bonus, name):
    expected, n_expected = _straight_line_return(goal, bonus)
    env = TwoGoalEnv()
    env.reset(seed=0)
    direction = np.subtract(goal, START)
    action = direction / np.max(np.abs(direction))  # full speed on the larger axis
    total, n, terminated, info = 0.0, 0, False, {}
    while not terminated:
        _, reward, terminated, truncated, info = env.step(action)
        total += reward
        n += 1
        assert not truncated and n < 100
    assert info["goal"] == name
    assert n == n_expected
    assert total == pytest.approx(expected, abs=1e-9)
    # the numbers themselves, worked out once: near 7 steps (0.93), far 15 steps (9.85)
    assert (n, round(total, 6)) == ((7, 0.93) if name == "near" else (15, 9.85))


def test_step_limit_truncates():
    env = gym.make("sb3_ppodice/TwoGoal-v0")
    env.reset(seed=0)
    for t in range(1, 201):
        _, reward, terminated, truncated, _ = env.step(np.zeros(2, np.float32))
        assert reward == pytest.approx(-0.01) and not terminated
        assert truncated == (t == 200)


def test_discrete_moves_are_the_nine_displacements():
    env = TwoGoalDiscreteEnv()
    seen = set()
    for a in range(9):
        env.reset(seed=0)
        before = np.array(START)
        obs, *_ = env.step(a)
        seen.add(tuple(np.round((obs - before) / 0.05).astype(int)))
    assert seen == {(dx, dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1)}
    assert env.action_space.n == 9


def test_positions_stay_in_the_square_and_continuous_actions_are_clipped():
    env = TwoGoalEnv()
    env.reset(seed=0)
    obs, *_ = env.step(np.array([0.0, -5.0]))  # clipped to -1: 0.1 - 0.05
    np.testing.assert_allclose(obs, [0.5, 0.05], atol=1e-7)
    obs, *_ = env.step(np.array([0.0, -1.0]))
    obs, *_ = env.step(np.array([0.0, -1.0]))
    np.testing.assert_allclose(obs, [0.5, 0.0], atol=1e-7)


def test_check_env_and_determinism():
    for env_id in ("sb3_ppodice/TwoGoal-v0", "sb3_ppodice/TwoGoalDiscrete-v0"):
        check_env(gym.make(env_id).unwrapped)
    env = gym.make("sb3_ppodice:sb3_ppodice/TwoGoal-v0")  # the form subprocesses and the zoo use
    runs = []
    for _ in range(2):
        env.reset(seed=3)
        env.action_space.seed(3)
        runs.append([env.step(env.action_space.sample())[0] for _ in range(20)])
    np.testing.assert_array_equal(np.array(runs[0]), np.array(runs[1]))
    assert env.unwrapped.render().shape == (64, 64, 3)


def test_tile_coding():
    env = TileCodingWrapper(gym.make("sb3_ppodice/TwoGoal-v0"))
    assert env.observation_space.shape == (16 * 4 * 4,)
    obs, _ = env.reset(seed=0)
    assert obs.sum() == 16 and set(np.unique(obs)) <= {0.0, 1.0}
    # one active tile per tiling, within that tiling's block of 16 features
    tiles = env.active_tiles([0.5, 0.1])
    assert list(tiles // 16) == list(range(16))
    # nearby points share most tiles, distant ones few
    near = len(set(env.active_tiles([0.5, 0.1])) & set(env.active_tiles([0.52, 0.11])))
    far = len(set(env.active_tiles([0.5, 0.1])) & set(env.active_tiles([0.9, 0.9])))
    assert near > 10 and far == 0
    with pytest.raises(ValueError, match="bounded Box"):
        TileCodingWrapper(gym.make("CartPole-v1"))
