"""
Episodes of many agents at once: each agent runs ``E`` episodes of the two-goal world per iteration in lock-step.

Randomness is per agent: every agent has its own ``torch.Generator`` and draws, at each iteration, a fixed block of
``E x max_steps x noise_dim`` numbers from it, used or not. An agent's episodes therefore depend on its own seed and
parameters only, never on which other agents share the batch.
"""

from collections.abc import Sequence
from dataclasses import dataclass

import torch as th

from sb3_ppodice.stepsize.batched.policies import Params, Policy
from sb3_ppodice.stepsize.batched.world import TwoGoalWorld

__all__ = ["Episodes", "collect", "draw_noise", "monte_carlo_returns", "take_steps"]


@dataclass
class Episodes:
    """
    One iteration's episodes of ``N`` agents, padded to the step limit ``T``.

    :param observation: float32 observations ``(N, E, T, 2)`` (zeros after an episode's end)
    :param taken: Move indices ``(N, E, T)`` or pre-squash Gaussian draws ``(N, E, T, 2)``
    :param reward: float64 rewards ``(N, E, T)``, zero after an episode's end
    :param valid: Whether step ``t`` belongs to the episode, ``(N, E, T)`` (a prefix of each row)
    :param far: Whether the episode ended in the far goal, ``(N, E)``
    :param deterministic: Per agent, whether every step was taken with probability exactly 1 (softmax) ``(N,)``
    :param terminated: Whether the episode ended in a goal (else it was truncated at the step limit), ``(N, E)``
    :param final_observation: float32 observation after each episode's last step, ``(N, E, 2)``
    """

    observation: th.Tensor
    taken: th.Tensor
    reward: th.Tensor
    valid: th.Tensor
    far: th.Tensor

    @property
    def returns(self) -> th.Tensor:
        """Undiscounted episode returns, float64 ``(N, E)``"""
        return self.reward.sum(dim=-1)

    @property
    def lengths(self) -> th.Tensor:
        """Episode lengths ``(N, E)``"""
        return self.valid.sum(dim=-1)

    deterministic: th.Tensor | None = None
    terminated: th.Tensor | None = None
    final_observation: th.Tensor | None = None

    def select(self, rows: th.Tensor) -> "Episodes":
        """:return: The episodes of the agents ``rows`` only"""

        def pick(value: th.Tensor | None) -> th.Tensor | None:
            return None if value is None or value.numel() == 0 else value[rows]

        fields = (self.observation, self.taken, self.reward, self.valid, self.far, self.deterministic, self.terminated)
        picked = [pick(value) for value in (*fields, self.final_observation)]
        return Episodes(*picked)  # type: ignore[arg-type]


def draw_noise(policy: Policy, generators: Sequence[th.Generator], n_episodes: int, max_steps: int) -> th.Tensor:
    """
    :return: Each agent's noise for one iteration, ``(N, E, T, noise_dim)``: uniforms (softmax) or standard
        normals (Gaussian), ``n_episodes * max_steps * noise_dim`` numbers from each agent's own generator
    """
    shape = (n_episodes, max_steps, policy.noise_dim)
    draw = th.rand if policy.discrete else th.randn
    return th.stack([draw(shape, generator=generator) for generator in generators])


def collect(policy: Policy, world: TwoGoalWorld, params: Params, noise: th.Tensor) -> Episodes:
    """
    Run ``E`` episodes per agent until every episode has terminated or hit the step limit.

    :param noise: From :func:`draw_noise`, ``(N, E, T, noise_dim)``
    """
    n_agents, n_episodes, max_steps = noise.shape[:3]
    # time-major buffers: each step writes one contiguous slice
    observation = th.zeros((max_steps, n_agents, n_episodes, 2), dtype=th.float32)
    taken_shape = (max_steps, n_agents, n_episodes) + (() if policy.discrete else (2,))
    taken = th.zeros(taken_shape, dtype=th.int64 if policy.discrete else th.float32)
    reward = th.zeros((max_steps, n_agents, n_episodes), dtype=th.float64)
    valid = th.zeros((max_steps, n_agents, n_episodes), dtype=th.bool)
    step_noise = noise.permute(2, 0, 1, 3).contiguous()
    far = th.zeros((n_agents, n_episodes), dtype=th.bool)
    ended = th.zeros((n_agents, n_episodes), dtype=th.bool)
    position = world.reset((n_agents, n_episodes))
    alive = th.ones((n_agents, n_episodes), dtype=th.bool)
    sure = th.ones(n_agents, dtype=th.bool)
    with th.no_grad():
        for t in range(max_steps):
            obs = position.to(th.float32)
            output = policy.output(params, policy.inputs(obs))
            action, draw = policy.draw(params, output, step_noise[t])
            if policy.discrete:
                sure &= ((output.max(dim=-1).values == 1.0) | ~alive).all(dim=1)
            step = world.step(position, action)
            observation[t] = obs
            taken[t] = draw
            reward[t] = th.where(alive, step.reward, 0.0)
            valid[t] = alive
            far |= alive & step.far
            ended |= alive & step.terminated
            position = th.where(alive[..., None], step.position, position)
            alive &= ~step.terminated
            if not alive.any():
                break
    # back to (N, E, T) and contiguous: reductions over a strided axis may group their sums by the batch's size
    return Episodes(
        observation.permute(1, 2, 0, 3).contiguous(),
        (taken.permute(1, 2, 0, 3) if taken.dim() == 4 else taken.permute(1, 2, 0)).contiguous(),
        reward.permute(1, 2, 0).contiguous(),
        valid.permute(1, 2, 0).contiguous(),
        far,
        sure if policy.discrete else th.zeros(n_agents, dtype=th.bool),
        ended,
        position.to(th.float32),
    )


def monte_carlo_returns(episodes: Episodes) -> th.Tensor:
    """
    ``G_t = sum_{k >= t} r_k`` within each episode (gamma = 1), as :func:`sb3_ppodice.stepsize.reinforce.episode_returns`
    computes it from an SB3 VecEnv's float32 rewards: summed in float64 from the end, returned as float32.

    :return: ``(N, E, T)`` float32, zero after an episode's end
    """
    rewards = episodes.reward.to(th.float32).to(th.float64)
    return rewards.flip(-1).cumsum(-1).flip(-1).to(th.float32)


def take_steps(values: th.Tensor, flat: th.Tensor, shape: tuple[int, int]) -> th.Tensor:
    """The entries at ``flat`` (flat indices into the first two axes) of an ``(N, W, ...)`` array, shaped ``shape``"""
    return values.reshape(-1, *values.shape[2:]).index_select(0, flat).view(*shape, *values.shape[2:])
