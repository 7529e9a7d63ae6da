"""REINFORCE: its update on a one-step bandit equals the hand-computed policy-gradient step."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3 import PPO

from sb3_ppodice import PPODICE
from sb3_ppodice.stepsize.policies import SquashedGaussianActorCriticPolicy
from sb3_ppodice.stepsize.reinforce import REINFORCE, episode_returns

PAYOFF = np.array([1.0, 0.0, 0.5])


class Bandit(gym.Env):
    observation_space = spaces.Box(0.0, 2.0, (1,), np.float32)
    action_space = spaces.Discrete(3)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.ones(1, np.float32), {}

    def step(self, action):
        return np.ones(1, np.float32), float(PAYOFF[int(action)]), True, False, {}


def test_update_equals_hand_computed_policy_gradient_step():
    lr, n = 0.1, 64
    model = REINFORCE(
        "MlpPolicy", Bandit(), learning_rate=lr, n_episodes=n, optimizer="sgd", seed=0, policy_kwargs={"net_arch": []}
    )
    w0 = model.policy.action_net.weight.detach().clone()  # logits = W * 1 + b
    b0 = model.policy.action_net.bias.detach().clone()
    model.learn(n)  # one update on n one-step episodes
    actions = model.rollout_buffer.actions.flatten().astype(int)
    assert len(actions) == n
    pi = th.softmax(w0[:, 0] + b0, dim=0).numpy()
    # grad of J = mean_i G_i (e_{a_i} - pi) (REINFORCE with one-step episodes), ascended with SGD
    grad = np.mean([PAYOFF[a] * (np.eye(3)[a] - pi) for a in actions], axis=0)
    np.testing.assert_allclose(model.policy.action_net.bias.detach().numpy(), b0.numpy() + lr * grad, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(model.policy.action_net.weight.detach().numpy()[:, 0], w0[:, 0].numpy() + lr * grad, rtol=1e-5)
    # and the estimate points where the analytic gradient pi_a (r_a - J) points
    analytic = pi * (PAYOFF - pi @ PAYOFF)
    assert np.dot(grad, analytic) > 0


def test_episode_returns_by_hand():
    rewards = np.array([1.0, 2.0, 3.0, 10.0, 1.0])
    starts = np.array([1, 0, 0, 1, 0])
    np.testing.assert_allclose(episode_returns(rewards, starts, 1.0), [6.0, 5.0, 3.0, 11.0, 1.0])
    np.testing.assert_allclose(episode_returns(rewards, starts, 0.5), [1 + 1 + 0.75, 2 + 1.5, 3.0, 10.5, 1.0])


@pytest.mark.parametrize("optimizer", ["sgd", "rmsprop", "adam"])
def test_optimizers_and_baseline(optimizer):
    model = REINFORCE(
        "MlpPolicy", "sb3_ppodice/TwoGoalDiscrete-v0", n_episodes=2, optimizer=optimizer, use_baseline=True, seed=0
    )
    assert isinstance(
        model.policy.optimizer, {"sgd": th.optim.SGD, "rmsprop": th.optim.RMSprop, "adam": th.optim.Adam}[optimizer]
    )
    model.learn(300)
    assert np.isfinite(model.logger.name_to_value["train/value_loss"])


def test_bad_parameters():
    with pytest.raises(ValueError, match=r"optimizer=.lbfgs.*sgd"):
        REINFORCE("MlpPolicy", "CartPole-v1", optimizer="lbfgs")
    with pytest.raises(ValueError, match="n_episodes"):
        REINFORCE("MlpPolicy", "CartPole-v1", n_episodes=0)


@pytest.mark.parametrize("algo", [PPO, PPODICE, REINFORCE])
def test_squashed_gaussian_policy_without_gsde(algo):
    kwargs = {"n_episodes": 2} if algo is REINFORCE else {"n_steps": 64, "batch_size": 32}
    model = algo(SquashedGaussianActorCriticPolicy, "sb3_ppodice/TwoGoal-v0", seed=0, **kwargs)
    assert model.policy.squash_output and not model.policy.use_sde
    model.learn(128)
    obs = model.get_env().reset()
    dist = model.policy.get_distribution(th.as_tensor(obs))
    samples = dist.sample()
    assert float(samples.abs().max()) <= 1.0  # tanh-squashed, then rescaled to the bounds by predict
    action, _ = model.predict(obs)
    assert model.action_space.contains(action[0].astype(np.float32))
