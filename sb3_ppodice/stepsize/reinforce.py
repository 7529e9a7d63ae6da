"""REINFORCE (Williams, 1992) in SB3 form: whole episodes, Monte-Carlo returns, optional learned baseline."""

from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.policies import ActorCriticCnnPolicy, ActorCriticPolicy, BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import obs_as_tensor
from stable_baselines3.common.vec_env import VecEnv
from torch.nn import functional as F

from sb3_ppodice.stepsize.policies import SquashedGaussianActorCriticPolicy

SelfREINFORCE = TypeVar("SelfREINFORCE", bound="REINFORCE")

OPTIMIZERS: dict[str, type[th.optim.Optimizer]] = {"sgd": th.optim.SGD, "rmsprop": th.optim.RMSprop, "adam": th.optim.Adam}
#: The step-size study's RMSprop, ``v <- v + beta (g^2 - v)`` with ``beta = 0.05``: torch's ``alpha = 1 - beta``
#: (torch's own default, ``alpha = 0.99``, is ``beta = 0.01``)
STUDY_RMSPROP_BETA = 0.05


def study_rmsprop_kwargs(given: dict[str, Any] | None = None) -> dict[str, Any]:
    """:return: ``given`` torch RMSprop arguments, with ``alpha`` the study's ``1 - beta`` unless ``given`` sets it"""
    return {"alpha": 1.0 - STUDY_RMSPROP_BETA, **(given or {})}


def episode_returns(rewards: np.ndarray, episode_starts: np.ndarray, gamma: float) -> np.ndarray:
    """
    Monte-Carlo returns ``G_t = sum_{k >= t} gamma^(k - t) r_k`` within each episode (no bootstrap, also at
    time-limit truncations: REINFORCE uses what it observed).

    :param rewards: Rewards in time order, shape ``(T,)``
    :param episode_starts: 1 where a new episode starts, shape ``(T,)``
    :param gamma: Discount factor
    :return: Returns, shape ``(T,)``
    """
    returns = np.zeros(len(rewards), dtype=np.float64)
    running = 0.0
    for t in range(len(rewards) - 1, -1, -1):
        ends_here = t == len(rewards) - 1 or episode_starts[t + 1] > 0.5
        running = rewards[t] + (0.0 if ends_here else gamma * running)
        returns[t] = running
    return returns.astype(np.float32)


def reinforce_loss(log_prob: th.Tensor, returns: th.Tensor, baseline: th.Tensor | None, n_episodes: int) -> th.Tensor:
    """
    ``-(1 / N) sum_episodes sum_t (G_t - b(s_t)) log pi(a_t | s_t)``: its gradient is the REINFORCE estimate of
    ``-grad J`` averaged over the ``N`` episodes of the batch (not over time steps, which would rescale the step
    size by the episode length).

    :param log_prob: ``log pi(a_t | s_t)`` with graph, shape ``(T,)``
    :param returns: ``G_t``, shape ``(T,)``
    :param baseline: ``b(s_t)`` (detached inside), or None
    :param n_episodes: ``N``
    """
    weights = returns if baseline is None else returns - baseline.detach()
    return -(weights * log_prob).sum() / n_episodes


class REINFORCE(OnPolicyAlgorithm):
    """
    REINFORCE with whole-episode Monte-Carlo returns, ``gamma = 1`` by default, an optional learned state-value
    baseline, and SGD, RMSprop or Adam. One update per ``n_episodes`` complete episodes (one env).

    A2C cannot stand in for it: A2C bootstraps with ``V`` at window ends and truncations.

    :param policy: ``"MlpPolicy"`` (softmax / Gaussian), ``"SquashedMlpPolicy"`` (tanh-squashed Gaussian) or a class
    :param env: The environment (a single env)
    :param learning_rate: Step size (or schedule)
    :param n_episodes: Episodes per update
    :param gamma: Discount factor (1 for the classic estimator)
    :param optimizer: ``"sgd"``, ``"rmsprop"`` or ``"adam"``
    :param optimizer_kwargs: Extra optimiser arguments (SB3's default ``eps=1e-5`` applies to Adam). RMSprop's
        ``alpha`` defaults to the step-size study's ``1 - 0.05 = 0.95`` (``v <- v + 0.05 (g^2 - v)``), not torch's 0.99
    :param use_baseline: Learn ``V(s)`` and subtract it from the returns
    :param vf_coef: Weight of the baseline's squared error
    :param ent_coef: Entropy bonus
    :param max_grad_norm: Gradient-norm clip (None: no clipping)
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        "MlpPolicy": ActorCriticPolicy,
        "CnnPolicy": ActorCriticCnnPolicy,
        "SquashedMlpPolicy": SquashedGaussianActorCriticPolicy,
    }

    def __init__(
        self,
        policy: str | type[ActorCriticPolicy],
        env: GymEnv | str,
        learning_rate: float | Schedule = 1e-3,
        n_episodes: int = 10,
        gamma: float = 1.0,
        optimizer: str = "adam",
        optimizer_kwargs: dict[str, Any] | None = None,
        use_baseline: bool = False,
        vf_coef: float = 0.5,
        ent_coef: float = 0.0,
        max_grad_norm: float | None = None,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ):
        if optimizer not in OPTIMIZERS:
            raise ValueError(f"optimizer={optimizer!r} is not supported: use one of {tuple(OPTIMIZERS)}")
        if not isinstance(n_episodes, int) or n_episodes < 1:
            raise ValueError(f"n_episodes={n_episodes!r} must be an integer >= 1")
        if not 0 <= gamma <= 1:
            raise ValueError(f"gamma={gamma!r} must be in [0, 1]")
        policy_kwargs = dict(policy_kwargs or {})
        if "optimizer_class" in policy_kwargs:
            raise ValueError("Pass the optimiser as optimizer='sgd'|'rmsprop'|'adam', not policy_kwargs['optimizer_class']")
        policy_kwargs["optimizer_class"] = OPTIMIZERS[optimizer]
        given = {**(policy_kwargs.get("optimizer_kwargs") or {}), **(optimizer_kwargs or {})}
        if optimizer == "rmsprop":
            given = study_rmsprop_kwargs(given)
        if given or optimizer_kwargs is not None:
            policy_kwargs["optimizer_kwargs"] = given
        super().__init__(
            policy,
            env,
            learning_rate=learning_rate,
            n_steps=1,  # unused: REINFORCE collects whole episodes
            gamma=gamma,
            gae_lambda=1.0,
            ent_coef=ent_coef,
            vf_coef=vf_coef,
            max_grad_norm=max_grad_norm if max_grad_norm is not None else float("inf"),
            use_sde=False,
            sde_sample_freq=-1,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=False,
            supported_action_spaces=(spaces.Box, spaces.Discrete, spaces.MultiDiscrete, spaces.MultiBinary),
        )
        if isinstance(self.observation_space, spaces.Dict):
            raise ValueError("REINFORCE does not support Dict observation spaces")
        if self.env is not None and self.env.num_envs != 1:
            raise ValueError(f"REINFORCE collects whole episodes from one env, got n_envs={self.env.num_envs}")
        self.n_episodes = n_episodes
        self.optimizer = optimizer
        self.use_baseline = use_baseline
        if _init_setup_model:
            self._setup_model()

    def collect_rollouts(
        self, env: VecEnv, callback: BaseCallback, rollout_buffer: RolloutBuffer, n_rollout_steps: int
    ) -> bool:
        """Collect ``n_episodes`` complete episodes into a fresh rollout buffer (``n_rollout_steps`` is ignored)."""
        assert self._last_obs is not None, "No previous observation was provided"
        self.policy.set_training_mode(False)
        observations: list[np.ndarray] = []
        actions_list, rewards, starts, log_probs = [], [], [], []
        callback.on_rollout_start()
        episodes = 0
        while episodes < self.n_episodes:
            with th.no_grad():
                obs_tensor = obs_as_tensor(self._last_obs, self.device)  # type: ignore[arg-type]
                actions, _, log_prob = self.policy(obs_tensor)
            actions = actions.cpu().numpy()
            clipped_actions = actions
            if isinstance(self.action_space, spaces.Box):
                if self.policy.squash_output:
                    clipped_actions = self.policy.unscale_action(clipped_actions)
                else:
                    clipped_actions = np.clip(actions, self.action_space.low, self.action_space.high)
            new_obs, reward, dones, infos = env.step(clipped_actions)
            self.num_timesteps += env.num_envs
            callback.update_locals(locals())
            if not callback.on_step():
                return False
            self._update_info_buffer(infos, dones)
            observations.append(self._last_obs)  # type: ignore[arg-type]
            actions_list.append(actions)
            rewards.append(reward)
            starts.append(self._last_episode_starts)
            log_probs.append(log_prob.cpu().numpy())
            self._last_obs = new_obs  # type: ignore[assignment]
            self._last_episode_starts = dones
            episodes += int(dones[0])

        buffer = RolloutBuffer(
            len(rewards), self.observation_space, self.action_space, device=self.device, gamma=self.gamma, gae_lambda=1.0
        )
        values = th.zeros((len(rewards), 1))
        stacked = np.stack(observations)  # (T, 1, *obs_shape)
        if self.use_baseline:
            with th.no_grad():
                values = self.policy.predict_values(obs_as_tensor(stacked[:, 0], self.device)).cpu()
        for t in range(len(rewards)):
            buffer.add(stacked[t], actions_list[t], rewards[t], starts[t], values[t], th.as_tensor(log_probs[t]))  # type: ignore[arg-type]
        reward_arr = np.asarray(rewards, dtype=np.float64).reshape(-1)
        start_arr = np.asarray(starts, dtype=np.float64).reshape(-1)
        buffer.returns[:, 0] = episode_returns(reward_arr, start_arr, self.gamma)
        buffer.advantages[:, 0] = buffer.returns[:, 0] - buffer.values[:, 0]
        self.rollout_buffer = buffer
        callback.update_locals(locals())
        callback.on_rollout_end()
        return True

    def train(self) -> None:
        """One gradient step on the REINFORCE loss over the episodes just collected."""
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        data = next(self.rollout_buffer.get(batch_size=None))
        actions = data.actions
        if isinstance(self.action_space, spaces.Discrete):
            actions = actions.long().flatten()
        values, log_prob, entropy = self.policy.evaluate_actions(data.observations, actions)
        values = values.flatten()
        policy_loss = reinforce_loss(log_prob, data.returns, values if self.use_baseline else None, self.n_episodes)
        loss = policy_loss
        value_loss = th.zeros(())
        if self.use_baseline:
            value_loss = F.mse_loss(data.returns, values)
            loss = loss + self.vf_coef * value_loss
        entropy_mean = -log_prob.mean() if entropy is None else entropy.mean()
        if self.ent_coef != 0:
            loss = loss - self.ent_coef * entropy_mean
        self.policy.optimizer.zero_grad()
        loss.backward()
        if np.isfinite(self.max_grad_norm):
            th.nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
        self.policy.optimizer.step()
        self._n_updates += 1
        self.logger.record("train/policy_gradient_loss", policy_loss.item())
        self.logger.record("train/value_loss", value_loss.item())
        self.logger.record("train/entropy", entropy_mean.item())
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        starts = th.as_tensor(self.rollout_buffer.episode_starts.flatten() > 0.5, device=data.returns.device)
        self.logger.record("train/episode_return_mean", float(data.returns[starts].mean()))

    def learn(
        self: SelfREINFORCE,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 1,
        tb_log_name: str = "REINFORCE",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfREINFORCE:
        return super().learn(total_timesteps, callback, log_interval, tb_log_name, reset_num_timesteps, progress_bar)
