"""PPODICE is a drop-in for PPO: every space and option SB3's PPO accepts trains, with the regulariser active."""

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.envs import (
    FakeImageEnv,
    IdentityEnv,
    IdentityEnvBox,
    IdentityEnvMultiBinary,
    IdentityEnvMultiDiscrete,
    SimpleMultiObsEnv,
)
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from sb3_ppodice import PPODICE

DICE_KEYS = (
    "train/divergence",
    "train/divergence_minibatch",
    "train/dice_lambda",
    "train/discriminator_loss",
    "train/regularizer_loss",
    "train/policy_gradient_loss",
    "train/value_loss",
)


def _learn(policy, env, steps=128, **kwargs):
    params = dict(n_steps=64, batch_size=32, n_epochs=2, seed=0, device="cpu")
    params.update(kwargs)
    model = PPODICE(policy, env, **params)
    model.learn(steps)
    for key in DICE_KEYS:
        assert key in model.logger.name_to_value, key
        assert np.isfinite(model.logger.name_to_value[key]), key
    assert model.logger.name_to_value["train/dice_lambda"] >= 0
    return model


CASES = {
    "box-pendulum": ("MlpPolicy", "Pendulum-v1", {}),
    "discrete-cartpole": ("MlpPolicy", "CartPole-v1", {}),
    "multidiscrete": ("MlpPolicy", IdentityEnvMultiDiscrete(dim=3, ep_length=20), {}),
    "multibinary": ("MlpPolicy", IdentityEnvMultiBinary(dim=3, ep_length=20), {}),
    "discrete-obs": ("MlpPolicy", IdentityEnv(dim=4, ep_length=20), {}),
    "dict-obs": ("MultiInputPolicy", SimpleMultiObsEnv(random_start=True), {}),
    "image": ("CnnPolicy", FakeImageEnv(screen_height=36, screen_width=36, n_channels=1), {"n_steps": 32, "batch_size": 16}),
    "image-box": (
        "CnnPolicy",
        FakeImageEnv(screen_height=36, screen_width=36, n_channels=1, discrete=False, action_dim=2),
        {"n_steps": 32, "batch_size": 16},
    ),
    "gsde": ("MlpPolicy", "Pendulum-v1", {"use_sde": True, "sde_sample_freq": 4}),
    "gsde-squashed": ("MlpPolicy", "Pendulum-v1", {"use_sde": True, "policy_kwargs": {"squash_output": True}}),
    "chi2": ("MlpPolicy", "Pendulum-v1", {"divergence": "chi2"}),
    "chi2-discrete": ("MlpPolicy", "CartPole-v1", {"divergence": "chi2"}),
    "episode-starts": ("MlpPolicy", "CartPole-v1", {"initial_states": "episode_starts"}),
    "episode-starts-box": ("MlpPolicy", "Pendulum-v1", {"initial_states": "episode_starts"}),
    "fixed-lambda": ("MlpPolicy", "Pendulum-v1", {"dice_lambda": 0.5, "n_disc_steps": 1, "disc_lr_factor": 1.0}),
    "constant-disc-lr": ("MlpPolicy", "Pendulum-v1", {"disc_lr_schedule": "constant", "learning_rate": lambda p: 1e-3 * p}),
    "custom-arch": (
        "MlpPolicy",
        "Pendulum-v1",
        {
            "policy_kwargs": {"net_arch": [16], "share_features_extractor": False},
            "disc_net_arch": [8, 8],
            "disc_activation_fn": th.nn.Tanh,
        },
    ),
    "box-float64": ("MlpPolicy", IdentityEnvBox(ep_length=20), {}),
    "disc-elu-autograd-path": ("MlpPolicy", "Pendulum-v1", {"disc_activation_fn": th.nn.ELU}),
}


@pytest.mark.parametrize("case", list(CASES))
def test_smoke(case):
    policy, env, kwargs = CASES[case]
    model = _learn(policy, env, **kwargs)
    obs = model.get_env().reset()
    action, _ = model.predict(obs, deterministic=True)
    assert model.action_space.contains(action[0]) or isinstance(model.action_space, spaces.Box)


def test_float64_action_space():
    env = IdentityEnvBox(ep_length=20)
    env.action_space = spaces.Box(-1.0, 1.0, (1,), np.float64)
    _learn("MlpPolicy", env)


def test_n_envs_and_vecnormalize():
    env = VecNormalize(make_vec_env("Pendulum-v1", n_envs=4, seed=0))
    model = _learn("MlpPolicy", env, steps=512)
    assert model.rollout_buffer.next_observations.shape == (64 * 4, 3)


def test_set_env_and_mode_switching():
    model = _learn("MlpPolicy", "CartPole-v1")
    model.set_env(DummyVecEnv([lambda: __import__("gymnasium").make("CartPole-v1")]))
    model.learn(64, reset_num_timesteps=False)
    model.policy.set_training_mode(False)
    assert not model.policy.training
    model.policy.set_training_mode(True)
    assert model.policy.training


def test_adaptive_lambda_is_positive_and_regularises():
    model = _learn("MlpPolicy", "Pendulum-v1", steps=256)
    assert model.logger.name_to_value["train/dice_lambda"] > 0
    assert model.logger.name_to_value["train/regularizer_loss"] != 0


@pytest.mark.skipif(not th.cuda.is_available(), reason="needs a CUDA device (runs on GPU machines only)")
def test_cuda():
    _learn("MlpPolicy", "Pendulum-v1", device="cuda")
