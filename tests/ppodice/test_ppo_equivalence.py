"""``dice_lambda=0.0`` is "PPO + divergence monitor": the policy update is bit-identical to PPO's."""

import numpy as np
import pytest
import torch as th
from stable_baselines3 import PPO

from sb3_ppodice import PPODICE

COMMON = dict(n_steps=256, batch_size=64, n_epochs=3, seed=3, device="cpu")


def _params(model) -> list[th.Tensor]:
    return [p.detach().clone() for p in model.policy.parameters()]


@pytest.mark.parametrize(
    "env_id, kwargs",
    [
        ("Pendulum-v1", {}),
        ("CartPole-v1", {}),
        ("Pendulum-v1", {"use_sde": True}),
        ("CartPole-v1", {"initial_states": "episode_starts", "divergence": "chi2"}),
        ("Pendulum-v1", {"disc_input": "policy_features"}),  # the features taken from PPO's own forward pass
        ("CartPole-v1", {"disc_input": "policy_features", "initial_states": "episode_starts"}),
        ("Pendulum-v1", {"disc_action_scale": "policy_std"}),  # one more policy pass per update, no noise drawn
        ("Pendulum-v1", {"use_sde": True, "disc_action_scale": "policy_std"}),
        ("Pendulum-v1", {"divergence_estimator": "chain"}),  # the closed-form KL and the ratios from PPO's own pass
        ("CartPole-v1", {"divergence_estimator": "chain", "initial_states": "episode_starts"}),
        ("Pendulum-v1", {"divergence_estimator": "chain", "use_sde": True, "disc_input": "policy_features"}),
    ],
)
def test_lambda_zero_equals_ppo_bit_for_bit(env_id, kwargs):
    dice_only = {
        k: v
        for k, v in kwargs.items()
        if k in ("initial_states", "divergence", "disc_input", "disc_action_scale", "divergence_estimator")
    }
    ppo_kwargs = {k: v for k, v in kwargs.items() if k not in dice_only}
    ppo = PPO("MlpPolicy", env_id, **COMMON, **ppo_kwargs).learn(1024)
    dice = PPODICE("MlpPolicy", env_id, dice_lambda=0.0, **COMMON, **ppo_kwargs, **dice_only).learn(1024)
    for a, b in zip(_params(ppo), _params(dice)):
        assert th.equal(a, b)
    # ... while the discriminator trained and the divergence was logged
    logged = dice.logger.name_to_value
    assert np.isfinite(logged["train/divergence"])
    assert logged["train/dice_lambda"] == 0.0
    assert logged["train/regularizer_loss"] == 0.0


def test_lambda_nonzero_changes_the_update():
    """The same comparison must be able to fail: with the regulariser on, the parameters differ."""
    ppo = PPO("MlpPolicy", "Pendulum-v1", **COMMON).learn(512)
    dice = PPODICE("MlpPolicy", "Pendulum-v1", dice_lambda=1.0, **COMMON).learn(512)
    assert any(not th.equal(a, b) for a, b in zip(_params(ppo), _params(dice)))
