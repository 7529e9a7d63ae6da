"""Invalid input raises ValueError naming the parameter and what is allowed, before any model is built."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import RolloutBuffer

from sb3_ppodice import PPODICE, DiceRolloutBuffer
from sb3_ppodice.common.ranges import NON_NEGATIVE, POSITIVE, REAL, Range, check_number


class _Subclass(DiceRolloutBuffer):
    pass


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"dice_lambda": -0.1}, "dice_lambda"),
        ({"dice_lambda": "max"}, "dice_lambda.*adaptive"),
        ({"dice_lambda": True}, "dice_lambda"),
        ({"dice_lambda": float("nan")}, "dice_lambda"),
        ({"n_disc_steps": 0}, "n_disc_steps.*>= 1"),
        ({"n_disc_steps": 2.5}, "n_disc_steps"),
        ({"divergence": "js"}, r"divergence='js'.*\('kl', 'chi2'\)"),
        ({"lambda_quantile": 0.0}, r"lambda_quantile.*\(0, 1\]"),
        ({"lambda_quantile": 1.5}, "lambda_quantile"),
        ({"disc_lr_factor": 0}, "disc_lr_factor"),
        ({"disc_lr_factor": "fast"}, "disc_lr_factor"),
        ({"disc_weight_decay": -1.0}, "disc_weight_decay"),
        ({"disc_output_penalty": -0.1}, "disc_output_penalty"),
        ({"disc_output_penalty": "big"}, "disc_output_penalty"),
        ({"disc_lr_schedule": "linear"}, "disc_lr_schedule.*follow"),
        ({"initial_states": "reset"}, "initial_states.*episode_starts"),
        ({"disc_net_arch": [64, -1]}, "disc_net_arch"),
        ({"disc_ortho_coef": -1e-4}, "disc_ortho_coef"),
        ({"disc_max_grad_norm": 0.0}, "disc_max_grad_norm"),
        ({"initial_states_capacity": 0}, "initial_states_capacity"),
        ({"disc_lr_factor": float("inf")}, "disc_lr_factor"),
        ({"disc_ortho_coef": float("inf")}, "disc_ortho_coef.*finite"),
        ({"target_divergence": 0.0}, "target_divergence.*> 0"),
        ({"target_divergence": float("nan")}, "target_divergence"),
        ({"disc_recycle_threshold": -0.1}, "disc_recycle_threshold"),
        ({"disc_recycle_threshold": 1.0}, r"disc_recycle_threshold.*\[0, 1\)"),
        ({"disc_recycle_threshold": "off"}, "disc_recycle_threshold"),
        ({"disc_net_arch": [0]}, "disc_net_arch.*positive integers"),
        ({"disc_gamma": 1.0}, r"disc_gamma=1.0.*\[0, 1\)"),
        ({"disc_gamma": 0.99, "gamma": 1.5}, r"gamma=1.5.*\[0, 1\]"),
        ({"disc_net_arch": [64, True]}, "disc_net_arch"),
        ({"disc_activation_fn": "relu"}, "disc_activation_fn='relu'.*torch.nn.Module subclass"),
        ({"disc_activation_fn": th.nn.ReLU()}, "disc_activation_fn"),
        ({"disc_features_extractor_class": "NatureCNN"}, "disc_features_extractor_class"),
        ({"gamma": 1.5}, r"gamma=1.5.*\[0, 1\)"),
        ({"gamma": 1.0}, "gamma"),
        ({"gamma": float("nan")}, "gamma"),
        ({"rollout_buffer_class": RolloutBuffer}, "rollout_buffer_class.*DiceRolloutBuffer"),
    ],
)
def test_bad_values(kwargs, match):
    with pytest.raises(ValueError, match=match):
        PPODICE("MlpPolicy", "Pendulum-v1", **kwargs)


def test_our_buffer_subclass_is_accepted():
    model = PPODICE("MlpPolicy", "Pendulum-v1", rollout_buffer_class=_Subclass, n_steps=64, batch_size=32)
    assert isinstance(model.rollout_buffer, _Subclass)


class _DictActionEnv(gym.Env):
    observation_space = spaces.Box(-1, 1, (2,), np.float32)
    action_space = spaces.Dict({"a": spaces.Discrete(2)})

    def reset(self, *, seed=None, options=None):
        return np.zeros(2, np.float32), {}

    def step(self, action):
        return np.zeros(2, np.float32), 0.0, True, False, {}


def test_unsupported_action_space():
    with pytest.raises(ValueError, match=r"action space.*Box, Discrete, MultiDiscrete, MultiBinary"):
        PPODICE("MlpPolicy", _DictActionEnv())


def test_from_ppo_names_a_missing_file(tmp_path):
    missing = tmp_path / "nope.zip"
    with pytest.raises(ValueError, match=r"nope.zip'.*no such file"):
        PPODICE.from_ppo(str(missing), env="CartPole-v1")


@pytest.mark.parametrize(
    "value, bounds, message",
    [
        (0, Range(1, integer=True), "n=0 must be an integer >= 1"),
        (2.0, Range(1, integer=True), "n=2.0 must be an integer >= 1"),
        (True, Range(1, integer=True), "n=True must be an integer >= 1"),
        (float("inf"), POSITIVE, "n=inf must be finite, a number > 0"),
        (float("nan"), REAL, r"n=nan must be a number \(not NaN\)"),
        ("1", NON_NEGATIVE, "n='1' must be a number >= 0"),
        (1.5, Range(0.0, 1.0, low_open=True), r"n=1.5 must be a number in \(0, 1\]"),
    ],
)
def test_check_number_names_the_value_and_the_range(value, bounds, message) -> None:
    with pytest.raises(ValueError, match=f"^{message}$"):
        check_number("n", value, bounds)


def test_check_number_lets_good_values_through() -> None:
    check_number("n", np.int64(3), Range(1, integer=True))
    check_number("n", None, Range(1, integer=True), allow_none=True)
    check_number("n", -float("inf"), REAL)
    check_number("n", 1, Range(0.0, 1.0, low_open=True))
