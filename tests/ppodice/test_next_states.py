"""s' is what it must be: the next stored state, the reset state after a termination, the true terminal state
after a time-limit truncation, and the observation after the rollout for the last row."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecNormalize

from sb3_ppodice import PPODICE

TERMINATE_AT = 3  # even episodes terminate after 3 steps
TRUNCATE_AT = 5  # odd episodes run into the time limit after 5 steps


class CounterEnv(gym.Env):
    """Observation ``(episode index, step in episode)``; terminates or truncates at known steps."""

    def __init__(self, dict_obs: bool = False):
        box = spaces.Box(0.0, 1e4, (2,), np.float32)
        self.observation_space = spaces.Dict({"x": box}) if dict_obs else box
        self.action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.dict_obs = dict_obs
        self.episode = -1
        self.t = 0

    def _obs(self):
        obs = np.array([self.episode, self.t], dtype=np.float32)
        return {"x": obs} if self.dict_obs else obs

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.episode += 1
        self.t = 0
        return self._obs(), {}

    def step(self, action):
        self.t += 1
        terminated = self.episode % 2 == 0 and self.t == TERMINATE_AT
        return self._obs(), 0.0, terminated, False, {}


def _make(dict_obs: bool):
    return gym.wrappers.TimeLimit(CounterEnv(dict_obs), max_episode_steps=TRUNCATE_AT)


def _flat(x):
    return x["x"] if isinstance(x, dict) else x


@pytest.mark.parametrize("dict_obs", [False, True])
@pytest.mark.parametrize("n_envs", [1, 3])
def test_next_states_at_terminations_and_truncations(dict_obs, n_envs):
    env = make_vec_env(lambda: _make(dict_obs), n_envs=n_envs)
    policy = "MultiInputPolicy" if dict_obs else "MlpPolicy"
    n_steps = 23
    model = PPODICE(policy, env, n_steps=n_steps, batch_size=n_steps * n_envs, n_epochs=1, seed=0)
    model.learn(n_steps * n_envs)
    buf = model.rollout_buffer
    obs = _flat(buf.observations).reshape(n_envs, n_steps, 2)  # flattened env-major by swap_and_flatten
    nxt = _flat(buf.next_observations).reshape(n_envs, n_steps, 2)
    last = _flat(model._last_obs)
    seen = {"step": 0, "terminated": 0, "truncated": 0}
    for e in range(n_envs):
        for t in range(n_steps):
            ep, k = obs[e, t]
            if ep % 2 == 0 and k + 1 == TERMINATE_AT:
                np.testing.assert_array_equal(nxt[e, t], [ep + 1, 0])  # the reset state: no (1 - done) cut
                if t + 1 < n_steps:
                    np.testing.assert_array_equal(nxt[e, t], obs[e, t + 1])
                seen["terminated"] += 1
            elif ep % 2 == 1 and k + 1 == TRUNCATE_AT:
                np.testing.assert_array_equal(nxt[e, t], [ep, TRUNCATE_AT])  # the true terminal state
                if t + 1 < n_steps:
                    assert obs[e, t + 1][1] == 0  # while the stored next row is the reset state
                seen["truncated"] += 1
            else:
                np.testing.assert_array_equal(nxt[e, t], [ep, k + 1])
                seen["step"] += 1
        if not (obs[e, -1][0] % 2 == 1 and obs[e, -1][1] + 1 == TRUNCATE_AT):
            np.testing.assert_array_equal(nxt[e, -1], last[e])  # the observation after the rollout
    assert seen["terminated"] > 0 and seen["truncated"] > 0


class _RecordTerminalObs(BaseCallback):
    def __init__(self):
        super().__init__()
        self.terminal = []

    def _on_step(self) -> bool:
        for i, info in enumerate(self.locals["infos"]):
            if info.get("TimeLimit.truncated", False):
                self.terminal.append((i, info["terminal_observation"].copy()))
        return True


def test_truncation_next_state_is_the_normalised_terminal_observation():
    env = VecNormalize(make_vec_env(lambda: _make(False), n_envs=2), norm_obs=True, norm_reward=False)
    model = PPODICE("MlpPolicy", env, n_steps=12, batch_size=24, n_epochs=1, seed=0)
    recorder = _RecordTerminalObs()
    model.learn(24, callback=recorder)
    nxt = model.rollout_buffer.next_observations.reshape(2, 12, 2)
    assert len(recorder.terminal) > 0
    for i, terminal in recorder.terminal:
        # the exact normalised terminal observation is one of that env's next states (normalised once, not twice)
        assert np.any(np.all(nxt[i] == terminal, axis=1)), (terminal, nxt[i])
