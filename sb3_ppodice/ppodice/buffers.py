"""
Rollout buffers that also know each stored state's true next state ``s'``.

SB3's :class:`~stable_baselines3.common.buffers.RolloutBuffer` stores ``(s_t, a_t)`` but no next states.
For row ``t`` of env ``i`` we take ``s'_t = s_{t+1}`` (the next stored observation of the same env) and, for
the last row, the observation after the rollout. That is already right at a true termination, where
``s_{t+1}`` is the reset observation: PPO-DICE treats the MDP as continuing from a fresh start (no
``(1 - done)`` cut, which makes the KL objective unbounded, see ``docs/algorithm.md``). At a time-limit
truncation the episode would have continued, so ``s'_t`` is the true terminal observation from
``infos[i]["terminal_observation"]`` (already normalised by ``VecNormalize``); those rows are stored
sparsely and patched in when the buffer is flattened.

The buffers also keep a FIFO of episode-start observations across rollouts, for
``initial_states="episode_starts"``, and, for ``divergence_estimator="chain"``, the rollout policy's distribution
parameters per flattened row (``old_distribution``, set by the update and handed out with each minibatch).
"""

from collections import deque
from collections.abc import Generator
from typing import Any, NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import DictRolloutBuffer, RolloutBuffer
from stable_baselines3.common.type_aliases import TensorDict
from stable_baselines3.common.vec_env import VecNormalize


class DiceRolloutBufferSamples(NamedTuple):
    observations: th.Tensor
    actions: th.Tensor
    old_values: th.Tensor
    old_log_prob: th.Tensor
    advantages: th.Tensor
    returns: th.Tensor
    next_observations: th.Tensor
    old_distribution: th.Tensor | None = None  # the rollout policy's distribution parameters (chain rule only)


class DiceDictRolloutBufferSamples(NamedTuple):
    observations: TensorDict
    actions: th.Tensor
    old_values: th.Tensor
    old_log_prob: th.Tensor
    advantages: th.Tensor
    returns: th.Tensor
    next_observations: TensorDict
    old_distribution: th.Tensor | None = None  # the rollout policy's distribution parameters (chain rule only)


class _NextObservationMixin:
    """Next-state bookkeeping shared by the flat and the Dict buffer."""

    buffer_size: int
    n_envs: int
    pos: int
    episode_starts: np.ndarray
    generator_ready: bool

    def _init_next_obs(self, initial_states_capacity: int) -> None:
        if initial_states_capacity < 1:
            raise ValueError(f"initial_states_capacity must be >= 1, got {initial_states_capacity}")
        self.initial_states_capacity = initial_states_capacity
        self._initial_states: deque[Any] = deque(maxlen=initial_states_capacity)

    def _reset_next_obs(self) -> None:
        # divergence_estimator="chain": the rollout policy's distribution parameters per flattened row (set by the update)
        self.old_distribution: th.Tensor | None = None
        self._truncations: dict[tuple[int, int], Any] = {}
        self._last_obs: Any = None
        self._starts_collected = False

    def add_truncation(self, env_idx: int, terminal_obs: Any) -> None:
        """
        Record the true next state of the row about to be added for env ``env_idx`` (a time-limit truncation).

        :param env_idx: Index of the env in the VecEnv
        :param terminal_obs: ``infos[env_idx]["terminal_observation"]``
        """
        self._truncations[(self.pos, env_idx)] = terminal_obs

    def set_last_observation(self, last_obs: Any) -> None:
        """:param last_obs: The observation after the rollout (``s'`` of the last row)"""
        self._last_obs = last_obs

    def _old_rows(self, batch_inds: np.ndarray) -> th.Tensor | None:
        """The rows ``batch_inds`` of :attr:`old_distribution` (None when it is not set)."""
        if self.old_distribution is None:
            return None
        return self.old_distribution[th.as_tensor(batch_inds, device=self.old_distribution.device)]

    @property
    def n_truncations(self) -> int:
        """Number of truncated rows in the current rollout."""
        return len(self._truncations)

    def prepare(self) -> None:
        """
        Flatten the rollout now, as the first ``get()`` does, and leave numpy's global random state where it was
        (SB3's ``get()`` draws the minibatch permutation from it before flattening; PPO's draw must not move).
        """
        if self.generator_ready:  # type: ignore[attr-defined]
            return
        state = np.random.get_state()
        next(self.get(batch_size=1))  # type: ignore[attr-defined]
        np.random.set_state(state)

    def _shifted(self, obs: np.ndarray, last: np.ndarray, key: str | None) -> np.ndarray:
        """``obs`` shifted one row up, the last row replaced by ``last``, truncated rows patched."""
        nxt = np.empty_like(obs)
        nxt[:-1] = obs[1:]
        nxt[-1] = np.asarray(last).reshape(nxt[-1].shape)
        for (t, env_idx), terminal in self._truncations.items():
            value = terminal[key] if key is not None else terminal
            nxt[t, env_idx] = np.asarray(value).reshape(nxt[t, env_idx].shape)
        return nxt

    def _collect_initial_states(self, observations: np.ndarray | dict[str, np.ndarray]) -> None:
        """Push this rollout's episode-start observations (in time order) into the FIFO, once per rollout."""
        if self._starts_collected:
            return
        self._starts_collected = True
        steps, envs = np.nonzero(self.episode_starts > 0.5)
        for t, e in zip(steps, envs):
            if isinstance(observations, dict):
                self._initial_states.append({k: v[t, e].copy() for k, v in observations.items()})
            else:
                self._initial_states.append(observations[t, e].copy())

    @property
    def n_initial_states(self) -> int:
        """Number of episode-start observations kept."""
        return len(self._initial_states)

    def _initial_states_array(self, indices: np.ndarray) -> np.ndarray | dict[str, np.ndarray]:
        items = [self._initial_states[i] for i in indices]
        if isinstance(items[0], dict):
            return {k: np.stack([it[k] for it in items]) for k in items[0]}
        return np.stack(items)


class DiceRolloutBuffer(_NextObservationMixin, RolloutBuffer):
    """
    :class:`~stable_baselines3.common.buffers.RolloutBuffer` with true next observations.

    :param initial_states_capacity: Size of the FIFO of episode-start observations
    """

    next_observations: np.ndarray

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        device: th.device | str = "auto",
        gae_lambda: float = 1,
        gamma: float = 0.99,
        n_envs: int = 1,
        initial_states_capacity: int = 10_000,
    ):
        self._init_next_obs(initial_states_capacity)
        super().__init__(buffer_size, observation_space, action_space, device, gae_lambda, gamma, n_envs)

    def reset(self) -> None:
        super().reset()
        self._reset_next_obs()

    def _prepare_next_observations(self) -> None:
        if self._last_obs is None:
            raise RuntimeError("set_last_observation() must be called before get(): the last row has no next state")
        last = self._last_obs
        if isinstance(self.observation_space, spaces.Discrete):
            last = np.asarray(last).reshape((self.n_envs, *self.obs_shape))  # type: ignore[misc]
        self.next_observations = self.swap_and_flatten(self._shifted(self.observations, last, None))
        self._collect_initial_states(self.observations)

    def get(self, batch_size: int | None = None) -> Generator[DiceRolloutBufferSamples, None, None]:  # type: ignore[override]
        if not self.generator_ready:
            self._prepare_next_observations()
        yield from super().get(batch_size)  # type: ignore[misc]

    def _get_samples(self, batch_inds: np.ndarray, env: VecNormalize | None = None) -> DiceRolloutBufferSamples:  # type: ignore[override]
        base = super()._get_samples(batch_inds, env)
        next_obs = self.to_torch(self.next_observations[batch_inds])
        return DiceRolloutBufferSamples(*base, next_observations=next_obs, old_distribution=self._old_rows(batch_inds))

    def sample_initial_states(self, rng: np.random.Generator, n: int) -> th.Tensor:
        """
        :param rng: A private generator (the global numpy state drives PPO's minibatch permutation)
        :param n: Number of states
        :return: ``n`` episode-start observations drawn uniformly (with replacement) from the FIFO
        """
        indices = rng.integers(0, len(self._initial_states), size=n)
        return self.to_torch(self._initial_states_array(indices))  # type: ignore[arg-type]

    def all_initial_states(self) -> th.Tensor:
        """:return: Every episode-start observation in the FIFO"""
        return self.to_torch(self._initial_states_array(np.arange(len(self._initial_states))))  # type: ignore[arg-type]


class DiceDictRolloutBuffer(_NextObservationMixin, DictRolloutBuffer):
    """
    :class:`~stable_baselines3.common.buffers.DictRolloutBuffer` with true next observations.

    :param initial_states_capacity: Size of the FIFO of episode-start observations
    """

    next_observations: dict[str, np.ndarray]  # type: ignore[assignment]

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Dict,
        action_space: spaces.Space,
        device: th.device | str = "auto",
        gae_lambda: float = 1,
        gamma: float = 0.99,
        n_envs: int = 1,
        initial_states_capacity: int = 10_000,
    ):
        self._init_next_obs(initial_states_capacity)
        super().__init__(buffer_size, observation_space, action_space, device, gae_lambda, gamma, n_envs)

    def reset(self) -> None:
        super().reset()
        self._reset_next_obs()

    def _prepare_next_observations(self) -> None:
        if self._last_obs is None:
            raise RuntimeError("set_last_observation() must be called before get(): the last row has no next state")
        self.next_observations = {}
        for key, obs in self.observations.items():
            last = np.asarray(self._last_obs[key]).reshape((self.n_envs, *self.obs_shape[key]))
            self.next_observations[key] = self.swap_and_flatten(self._shifted(obs, last, key))
        self._collect_initial_states(self.observations)

    def get(self, batch_size: int | None = None) -> Generator[DiceDictRolloutBufferSamples, None, None]:  # type: ignore[override]
        if not self.generator_ready:
            self._prepare_next_observations()
        yield from super().get(batch_size)  # type: ignore[misc]

    def _get_samples(  # type: ignore[override]
        self, batch_inds: np.ndarray, env: VecNormalize | None = None
    ) -> DiceDictRolloutBufferSamples:
        base = super()._get_samples(batch_inds, env)
        next_obs = {key: self.to_torch(obs[batch_inds]) for key, obs in self.next_observations.items()}
        return DiceDictRolloutBufferSamples(*base, next_observations=next_obs, old_distribution=self._old_rows(batch_inds))

    def sample_initial_states(self, rng: np.random.Generator, n: int) -> TensorDict:
        """See :meth:`DiceRolloutBuffer.sample_initial_states`."""
        indices = rng.integers(0, len(self._initial_states), size=n)
        arrays = self._initial_states_array(indices)
        return {k: self.to_torch(v) for k, v in arrays.items()}  # type: ignore[union-attr]

    def all_initial_states(self) -> TensorDict:
        """:return: Every episode-start observation in the FIFO"""
        arrays = self._initial_states_array(np.arange(len(self._initial_states)))
        return {k: self.to_torch(v) for k, v in arrays.items()}  # type: ignore[union-attr]
