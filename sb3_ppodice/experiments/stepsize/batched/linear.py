"""
The fast path of linear (tile-coded) policies: episodes stored as a flat list of the steps actually taken, and the
REINFORCE gradient in closed form.

A linear policy reads 16 active tiles per state, so its forward pass is an embedding-bag sum and its gradient a
scatter of ``d loss / d output`` onto those tiles. Only the rows of running episodes are computed at each step.
Every per-agent sum is an ``index_add_`` in the order of that agent's own steps (time, then episode), which is
sequential on one thread: an agent's gradient is the same bit for bit whichever agents share the batch.
"""

from dataclasses import dataclass

import torch as th
from torch.nn import functional as F

from sb3_ppodice.experiments.stepsize.batched.policies import (
    Params,
    Policy,
    categorical_draw,
    log_softmax_at,
    softmax,
    squashed_log_prob,
)
from sb3_ppodice.experiments.stepsize.batched.rollout import Episodes, monte_carlo_returns
from sb3_ppodice.experiments.stepsize.batched.world import TwoGoalWorld

__all__ = ["Steps", "collect_steps", "linear_gradients", "linear_output", "log_prob_steps"]


@dataclass
class Steps:
    """
    The steps of one iteration in time-major order, with what the collecting policy computed at each.

    :param episodes: The dense rewards / validity / goals (observations and draws are not kept there)
    :param agent: Agent of each step ``(S,)``
    :param slot: Index of each step in the flattened ``(N, E, T)`` grid ``(S,)``
    :param tiles: Active tiles ``(S, n_tilings)`` (int16)
    :param taken: Move index ``(S,)`` or pre-squash draw ``(S, 2)``
    :param output: Probabilities ``(S, 9)`` or Gaussian means ``(S, 2)`` at collection
    :param value: The baseline at collection ``(S,)`` (None without a baseline)
    """

    episodes: Episodes
    agent: th.Tensor
    slot: th.Tensor
    tiles: th.Tensor
    taken: th.Tensor
    output: th.Tensor
    value: th.Tensor | None

    def deterministic(self, n_agents: int) -> th.Tensor:
        """:return: Per agent, whether every step was taken with probability exactly 1 (softmax), ``(N,)``"""
        uncertain = (self.output.max(dim=-1).values != 1.0).to(th.int64)
        return th.zeros(n_agents, dtype=th.int64).index_add_(0, self.agent, uncertain) == 0


def linear_output(policy: Policy, params: Params, prefix: str, agent: th.Tensor, tiles: th.Tensor) -> th.Tensor:
    """:return: The linear head ``prefix`` (``"pi_"`` or ``"vf_"``) on rows of ``(agent, tiles)``, ``(R, out)``"""
    weight = params[f"{prefix}w0"]
    n_agents, n_features, out = weight.shape
    rows = tiles.to(th.int64) + (agent * n_features)[:, None]
    return F.embedding_bag(rows, weight.reshape(n_agents * n_features, out), mode="sum") + params[f"{prefix}b0"][agent]


def collect_steps(policy: Policy, world: TwoGoalWorld, params: Params, noise: th.Tensor) -> Steps:
    """Run ``E`` episodes per agent of a linear policy (see :func:`~.rollout.collect`), computing running rows only."""
    n_agents, n_episodes, max_steps = noise.shape[:3]
    reward = th.zeros((n_agents, n_episodes, max_steps), dtype=th.float64)
    valid = th.zeros((n_agents, n_episodes, max_steps), dtype=th.bool)
    far = th.zeros(n_agents * n_episodes, dtype=th.bool)
    position = world.reset((n_agents * n_episodes,))
    rows = th.arange(n_agents * n_episodes)
    parts: dict[str, list[th.Tensor]] = {name: [] for name in ("agent", "slot", "tiles", "taken", "output", "value")}
    flat_noise = noise.reshape(n_agents * n_episodes, max_steps, -1)
    with th.no_grad():
        for t in range(max_steps):
            agent = rows // n_episodes
            obs = position[rows].to(th.float32)
            tiles = policy.tiles.active(obs)
            out = linear_output(policy, params, "pi_", agent, tiles)
            if policy.discrete:
                out = softmax(out)
                taken = categorical_draw(out, flat_noise[rows, t])
                action = taken
            else:
                taken = out + params["log_std"].exp()[agent] * flat_noise[rows, t]
                action = th.tanh(taken)
            step = world.step(position[rows], action)
            slot = rows * max_steps + t
            reward.view(-1)[slot] = step.reward
            valid.view(-1)[slot] = True
            far[rows] = step.far
            position[rows] = step.position
            parts["agent"].append(agent)
            parts["slot"].append(slot)
            parts["tiles"].append(tiles.to(th.int16))
            parts["taken"].append(taken)
            parts["output"].append(out)
            if policy.baseline:
                parts["value"].append(linear_output(policy, params, "vf_", agent, tiles).squeeze(-1))
            rows = rows[~step.terminated]
            if rows.numel() == 0:
                break
    joined = {name: th.cat(values) for name, values in parts.items() if values}
    episodes = Episodes(th.empty(0), th.empty(0), reward, valid, far.view(n_agents, n_episodes))
    return Steps(
        episodes, joined["agent"], joined["slot"], joined["tiles"], joined["taken"], joined["output"], joined.get("value")
    )


_CHUNK_STEPS = 8192  # steps scattered at once: keeps the repeated rows (16 per step) in cache


def _scatter(grads: Params, prefix: str, steps: Steps, d_out: th.Tensor, n_features: int) -> None:
    """Add ``sum_steps phi(s) d_out`` to the weights and ``sum_steps d_out`` to the bias of head ``prefix``."""
    weight = grads[f"{prefix}w0"]
    n_agents, _, out = weight.shape
    flat = weight.view(n_agents * n_features, out)
    n_tilings = steps.tiles.shape[1]
    for start in range(0, len(d_out), _CHUNK_STEPS):
        part = slice(start, start + _CHUNK_STEPS)
        rows = (steps.tiles[part].to(th.int64) + (steps.agent[part] * n_features)[:, None]).reshape(-1)
        flat.index_add_(0, rows, d_out[part, None, :].expand(-1, n_tilings, out).reshape(-1, out))
    grads[f"{prefix}b0"].index_add_(0, steps.agent, d_out)


def linear_gradients(policy: Policy, params: Params, steps: Steps, vf_coef: float = 0.5) -> Params:
    """
    The REINFORCE gradient (:func:`~.reinforce.reinforce_gradients`) of linear policies in closed form:
    softmax ``d loss / d logits = k (pi - e_a)``, Gaussian ``d loss / d mean = -k (u - mean) / std^2`` and
    ``d loss / d log_std = -k ((u - mean)^2 / std^2 - 1)``, with ``k = (G - b) / E`` per step.
    """
    n_episodes = steps.episodes.valid.shape[1]
    n_features = policy.tiles.n_features
    target = monte_carlo_returns(steps.episodes).view(-1)[steps.slot]
    advantage = target if steps.value is None else target - steps.value
    weight = advantage / n_episodes  # d loss / d log pi = -weight
    grads = {key: th.zeros_like(value) for key, value in params.items()}
    if policy.discrete:
        d_out = steps.output * weight[:, None]
        d_out.view(-1).index_add_(0, th.arange(len(weight)) * d_out.shape[1] + steps.taken, -weight)
    else:
        std = params["log_std"].exp()[steps.agent]
        z = (steps.taken - steps.output) / std
        d_out = -weight[:, None] * z / std
        grads["log_std"].index_add_(0, steps.agent, -weight[:, None] * (z * z - 1.0))
    _scatter(grads, "pi_", steps, d_out, n_features)
    if steps.value is not None:
        n_steps = steps.episodes.valid.sum(dim=(1, 2)).clamp_min(1).to(th.float32)
        d_value = vf_coef * 2.0 * (steps.value - target) / n_steps[steps.agent]
        _scatter(grads, "vf_", steps, d_value[:, None], n_features)
    return grads


def log_prob_steps(policy: Policy, params: Params, steps: Steps) -> th.Tensor:
    """:return: ``log pi(a | s)`` of each step under ``params`` (for tests and diagnostics), ``(S,)``"""
    out = linear_output(policy, params, "pi_", steps.agent, steps.tiles)
    if policy.discrete:
        return log_softmax_at(out, steps.taken)
    return squashed_log_prob(out, params["log_std"][steps.agent], steps.taken)
