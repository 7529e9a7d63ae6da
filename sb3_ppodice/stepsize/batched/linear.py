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

from sb3_ppodice.stepsize.batched.policies import (
    Params,
    Policy,
    categorical_draw,
    softmax,
)
from sb3_ppodice.stepsize.batched.rollout import Episodes, monte_carlo_returns
from sb3_ppodice.stepsize.batched.world import TwoGoalWorld

__all__ = ["Steps", "collect_steps", "linear_gradients"]


@dataclass
class Steps:
    """
    The steps of one iteration in time-major order, with what the collecting policy computed at each.

    :param episodes: The dense rewards / validity / goals (observations and draws are not kept there)
    :param agent: Agent of each step ``(S,)``
    :param slot: Index of each step in the flattened ``(N, E, T)`` grid ``(S,)``
    :param cell: Tile-coding cell of each step's observation ``(S,)`` (:meth:`~.world.TileCoder.cells`)
    :param taken: Move index ``(S,)`` or pre-squash draw ``(S, 2)``
    :param output: Probabilities ``(S, 9)`` or Gaussian means ``(S, 2)`` at collection
    :param value: The baseline at collection ``(S,)`` (None without a baseline)
    """

    episodes: Episodes
    agent: th.Tensor
    slot: th.Tensor
    cell: th.Tensor
    taken: th.Tensor
    output: th.Tensor
    value: th.Tensor | None

    def deterministic(self, n_agents: int) -> th.Tensor:
        """:return: Per agent, whether every step was taken with probability exactly 1 (softmax), ``(N,)``"""
        uncertain = (self.output.max(dim=-1).values != 1.0).to(th.int64)
        return th.zeros(n_agents, dtype=th.int64).index_add_(0, self.agent, uncertain) == 0


def _bag_table(params: Params, prefix: str) -> th.Tensor:
    """The head's weights ``(N * F, out)`` followed by its biases ``(N, out)``: one embedding-bag table."""
    weight = params[f"{prefix}w0"]
    n_agents, n_features, out = weight.shape
    return th.cat([weight.reshape(n_agents * n_features, out), params[f"{prefix}b0"]])


def _bag_rows(tiles: th.Tensor, agent: th.Tensor, n_agents: int, n_features: int) -> th.Tensor:
    """Each row's tiles in :func:`_bag_table` and, last, its agent's bias row"""
    offset = (agent * n_features)[:, None]
    return th.cat([tiles + offset, (n_agents * n_features + agent)[:, None]], dim=1)


def collect_steps(policy: Policy, world: TwoGoalWorld, params: Params, noise: th.Tensor) -> Steps:
    """Run ``E`` episodes per agent of a linear policy (see :func:`~.rollout.collect`), computing running rows only."""
    n_agents, n_episodes, max_steps = noise.shape[:3]
    n_features = policy.tiles.n_features
    tables = {prefix: _bag_table(params, prefix) for prefix in (("pi_", "vf_") if policy.baseline else ("pi_",))}
    std = params["log_std"].exp() if not policy.discrete else None
    position = world.reset((n_agents * n_episodes,))  # of the running rows only
    rows = th.arange(n_agents * n_episodes)
    names = ("agent", "slot", "cell", "taken", "output", "value", "reward", "far_row")
    parts: dict[str, list[th.Tensor]] = {name: [] for name in names}
    step_noise = noise.reshape(n_agents * n_episodes, max_steps, -1).transpose(0, 1)  # (T, N * E, noise_dim)
    with th.no_grad():
        for t in range(max_steps):
            agent = rows // n_episodes
            cell = policy.tiles.cells(position.to(th.float32))
            bag = _bag_rows(policy.tiles.tiles(cell), agent, n_agents, n_features)
            out = F.embedding_bag(bag, tables["pi_"], mode="sum")
            if policy.discrete:
                out = softmax(out)
                taken = categorical_draw(out, step_noise[t][rows])
                action = taken
            else:
                assert std is not None
                taken = out + std[agent] * step_noise[t][rows]
                action = th.tanh(taken)
            step = world.step(position, action)
            parts["agent"].append(agent)
            parts["slot"].append(rows * max_steps + t)
            parts["cell"].append(cell)
            parts["taken"].append(taken)
            parts["output"].append(out)
            parts["reward"].append(step.reward)
            if policy.baseline:
                parts["value"].append(F.embedding_bag(bag, tables["vf_"], mode="sum").squeeze(-1))
            if step.far.any():
                parts["far_row"].append(rows[step.far])
            running = ~step.terminated
            rows, position = rows[running], step.position[running]
            if rows.numel() == 0:
                break
    joined = {name: th.cat(values) for name, values in parts.items() if values}
    reward = th.zeros(n_agents * n_episodes * max_steps, dtype=th.float64)
    valid = th.zeros(n_agents * n_episodes * max_steps, dtype=th.bool)
    reward[joined["slot"]] = joined["reward"]
    valid[joined["slot"]] = True
    far = th.zeros(n_agents * n_episodes, dtype=th.bool)
    if "far_row" in joined:
        far[joined["far_row"]] = True
    shape = (n_agents, n_episodes, max_steps)
    episodes = Episodes(th.empty(0), th.empty(0), reward.view(shape), valid.view(shape), far.view(n_agents, n_episodes))
    return Steps(
        episodes, joined["agent"], joined["slot"], joined["cell"], joined["taken"], joined["output"], joined.get("value")
    )


def _scatter(grads: Params, prefix: str, policy: Policy, steps: Steps, d_out: th.Tensor) -> None:
    """
    Add ``sum_steps phi(s) d_out`` to the weights and ``sum_steps d_out`` to the bias of head ``prefix``: the steps'
    ``d_out`` are first summed per (agent, cell) in step order (all steps of a cell share their tiles), then each
    visited cell's sum is added to its tiles, in cell order.
    """
    weight = grads[f"{prefix}w0"]
    n_agents, n_features, out = weight.shape
    coder = policy.tiles
    key = steps.agent * coder.n_cells + steps.cell
    sums = th.zeros((n_agents * coder.n_cells, out), dtype=d_out.dtype).index_add_(0, key, d_out)
    visited = th.zeros(n_agents * coder.n_cells, dtype=th.bool)
    visited[key] = True
    keys = visited.nonzero().squeeze(1)
    rows = coder.tiles(keys % coder.n_cells) + ((keys // coder.n_cells) * n_features)[:, None]
    source = sums[keys][:, None, :].expand(-1, coder.n_tilings, out).reshape(-1, out)
    weight.view(n_agents * n_features, out).index_add_(0, rows.reshape(-1), source)
    grads[f"{prefix}b0"].index_add_(0, steps.agent, d_out)


def linear_gradients(policy: Policy, params: Params, steps: Steps, vf_coef: float = 0.5) -> Params:
    """
    The REINFORCE gradient (:func:`~.reinforce.reinforce_gradients`) of linear policies in closed form:
    softmax ``d loss / d logits = k (pi - e_a)``, Gaussian ``d loss / d mean = -k (u - mean) / std^2`` and
    ``d loss / d log_std = -k ((u - mean)^2 / std^2 - 1)``, with ``k = (G - b) / E`` per step.
    """
    n_episodes = steps.episodes.valid.shape[1]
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
    _scatter(grads, "pi_", policy, steps, d_out)
    if steps.value is not None:
        n_steps = steps.episodes.valid.sum(dim=(1, 2)).clamp_min(1).to(th.float32)
        d_value = vf_coef * 2.0 * (steps.value - target) / n_steps[steps.agent]
        _scatter(grads, "vf_", policy, steps, d_value[:, None])
    return grads
