"""
Batched policies of the step-size study: a softmax over the 9 moves or a tanh-squashed Gaussian in ``[-1, 1]^2``,
each linear on the tile coding (16 tilings x 4 tiles per dimension) or a 2 x 32 ReLU network on the position.

Parameters are plain tensors with a leading agent axis (``(N, ...)``), kept in a ``dict``; every function takes
them explicitly, so one agent's numbers never depend on the others in the batch. The layout and initialisation
are those of SB3's ``ActorCriticPolicy`` with ``net_arch=[]`` (linear) or ``net_arch=[32, 32]`` and ReLU: an
action head with orthogonal gain 0.01, hidden layers with gain sqrt(2), a value head with gain 1 (only with a
baseline), zero biases and, for the Gaussian, a state-independent ``log_std`` starting at 0.
"""

import functools
import itertools
import math
from dataclasses import dataclass
from typing import Any

import torch as th
from torch.nn import functional as F

from sb3_ppodice.common.distributions import categorical_entropy, discretized_gaussian_entropy
from sb3_ppodice.stepsize.batched.world import TileCoder

__all__ = [
    "APPROXIMATORS",
    "HIDDEN",
    "POLICIES",
    "Params",
    "Policy",
    "categorical_draw",
    "log_softmax_at",
    "softmax",
    "squashed_log_prob",
]

Params = dict[str, th.Tensor]

#: Policy parameterisations and function approximators the engine knows
POLICIES = ("softmax", "squashed_gaussian")
APPROXIMATORS = ("linear", "mlp")
#: Hidden layers of the ``mlp`` approximator
HIDDEN = (32, 32)
_N_MOVES = 9
_ACTION_DIM = 2
_SQUASH_EPS = 1e-6  # SB3's SquashedDiagGaussianDistribution epsilon


def softmax(logits: th.Tensor) -> th.Tensor:
    """Softmax over the last axis (``torch.softmax`` is several times slower on a last axis of 9)."""
    exp = (logits - logits.amax(dim=-1, keepdim=True)).exp_()
    return exp.div_(exp.sum(dim=-1, keepdim=True))


def log_softmax_at(logits: th.Tensor, index: th.Tensor) -> th.Tensor:
    """``log_softmax(logits)[index]`` over the last axis, differentiable, without ``torch.log_softmax`` (slow on 9)."""
    top = logits.amax(dim=-1, keepdim=True).detach()
    log_norm = (logits - top).exp().sum(dim=-1).log() + top.squeeze(-1)
    return logits.gather(-1, index.unsqueeze(-1)).squeeze(-1) - log_norm


def categorical_draw(probs: th.Tensor, uniform: th.Tensor) -> th.Tensor:
    """
    Inverse-CDF draw: the first index whose cumulative probability exceeds ``u``. A one-hot distribution gives its
    action for every ``u`` in ``[0, 1)``, so a deterministic policy's episodes do not depend on its noise.

    :param probs: ``(..., k)``
    :param uniform: ``(..., 1)`` in ``[0, 1)``
    :return: ``(...)`` int64
    """
    return (probs.cumsum(dim=-1) <= uniform).sum(dim=-1).clamp_(max=probs.shape[-1] - 1)


def squashed_log_prob(mean: th.Tensor, log_std: th.Tensor, u: th.Tensor) -> th.Tensor:
    """:return: ``log pi(tanh u)`` of a tanh-squashed diagonal Gaussian, SB3's formula, summed over the last axis"""
    z = (u - mean) / log_std.exp()
    gaussian = -0.5 * z * z - log_std - 0.5 * math.log(2 * math.pi)
    correction = th.log(1.0 - th.tanh(u) ** 2 + _SQUASH_EPS)
    return (gaussian - correction).sum(dim=-1)


class TileSum(th.autograd.Function):
    """
    ``table[rows].sum(1)`` with a backward that is a sequential ``index_add_`` in row order (torch's dense embedding
    backward sorts the indices, and is several times slower on these small bags).
    """

    @staticmethod
    def forward(ctx: Any, table: th.Tensor, rows: th.Tensor) -> th.Tensor:
        ctx.save_for_backward(rows)
        ctx.n_rows = table.shape[0]
        return F.embedding(rows, table).sum(dim=1)  # the gather-then-sum the engine has always used (same rounding)

    @staticmethod
    def backward(ctx: Any, grad: th.Tensor) -> tuple[th.Tensor, None]:
        (rows,) = ctx.saved_tensors
        out = grad.shape[1]
        table_grad = th.zeros((ctx.n_rows, out), dtype=grad.dtype)
        source = grad[:, None, :].expand(-1, rows.shape[1], out).reshape(-1, out)
        table_grad.index_add_(0, rows.reshape(-1), source)
        return table_grad, None


@functools.lru_cache(maxsize=8)
def _tile_coder(n_tilings: int, n_tiles: int) -> TileCoder:
    return TileCoder(n_tilings, n_tiles)


@dataclass(frozen=True)
class Policy:
    """
    One policy family; all methods act on a batch of agents.

    :param kind: ``"softmax"`` or ``"squashed_gaussian"``
    :param approximator: ``"linear"`` (on the tile coding) or ``"mlp"`` (2 x 32 ReLU on the position)
    :param baseline: Whether a learned state-value baseline (same approximator, own head) is part of the parameters
    :param n_tilings: Tilings of the tile coding
    :param n_tiles: Tiles per dimension
    """

    kind: str
    approximator: str
    baseline: bool = False
    n_tilings: int = 16
    n_tiles: int = 4

    def __post_init__(self) -> None:
        if self.kind not in POLICIES:
            raise ValueError(f"policy {self.kind!r} is not supported: use one of {POLICIES}")
        if self.approximator not in APPROXIMATORS:
            raise ValueError(f"approximator {self.approximator!r} is not supported: use one of {APPROXIMATORS}")

    @property
    def discrete(self) -> bool:
        """Whether actions are the 9 discrete moves"""
        return self.kind == "softmax"

    @property
    def out_dim(self) -> int:
        """Logits (softmax) or Gaussian means per state"""
        return _N_MOVES if self.discrete else _ACTION_DIM

    @property
    def noise_dim(self) -> int:
        """Random numbers per action: one uniform (softmax) or two standard normals (Gaussian)"""
        return 1 if self.discrete else _ACTION_DIM

    @property
    def tiles(self) -> TileCoder:
        """The tile coder (one per ``(n_tilings, n_tiles)``, built once)"""
        return _tile_coder(self.n_tilings, self.n_tiles)

    # ----------------------------------------------------------------------------------------------------------------
    # Parameters

    def _layer_shapes(self, out: int) -> list[tuple[int, int]]:
        if self.approximator == "linear":
            return [(self.tiles.n_features, out)]
        sizes = [_ACTION_DIM, *HIDDEN, out]
        return list(itertools.pairwise(sizes))

    def _init_net(self, prefix: str, out: int, head_gain: float, generator: th.Generator) -> Params:
        shapes = self._layer_shapes(out)
        params: Params = {}
        for index, (n_in, n_out) in enumerate(shapes):
            gain = head_gain if index == len(shapes) - 1 else math.sqrt(2)
            weight = th.empty(n_out, n_in)  # torch.nn.Linear's layout, transposed below
            th.nn.init.orthogonal_(weight, gain=gain, generator=generator)
            params[f"{prefix}w{index}"] = weight.T.contiguous()
            params[f"{prefix}b{index}"] = th.zeros(n_out)
        return params

    def init(self, generator: th.Generator) -> Params:
        """
        :param generator: The agent's own generator (drawn from in a fixed order: policy, then value)
        :return: One agent's parameters (no agent axis)
        """
        params = self._init_net("pi_", self.out_dim, 0.01, generator)
        if not self.discrete:
            params["log_std"] = th.zeros(_ACTION_DIM)
        if self.baseline:
            params.update(self._init_net("vf_", 1, 1.0, generator))
        return params

    # ----------------------------------------------------------------------------------------------------------------
    # Forward passes; ``inputs`` are the tile indices ``(N, B, n_tilings)`` or the positions ``(N, B, 2)``

    def inputs(self, observation: th.Tensor) -> th.Tensor:
        """
        :param observation: float32 observations ``(N, B, 2)``
        :return: What the approximator reads: active tile indices (linear) or the observation (mlp)
        """
        return self.tiles.active(observation) if self.approximator == "linear" else observation

    def _net(self, params: Params, prefix: str, inputs: th.Tensor) -> th.Tensor:
        if self.approximator == "linear":
            weight = params[f"{prefix}w0"]  # (N, F, out)
            n_agents, n_features, out = weight.shape
            offset = (th.arange(n_agents) * n_features).view(n_agents, 1, 1)
            rows = (inputs + offset).reshape(-1, inputs.shape[-1])
            summed = TileSum.apply(weight.reshape(n_agents * n_features, out), rows)
            return summed.view(*inputs.shape[:-1], out) + params[f"{prefix}b0"][:, None, :]
        x = inputs
        n_layers = len(HIDDEN) + 1
        for index in range(n_layers):
            weight, bias = params[f"{prefix}w{index}"], params[f"{prefix}b{index}"]
            if weight.shape[-1] == 1:  # the value head: a batched matrix-vector product is not batch-size invariant
                x = (x * weight[:, None, :, 0]).sum(dim=-1, keepdim=True) + bias[:, None, :]
            else:
                x = th.baddbmm(bias[:, None, :], x, weight)
            if index < n_layers - 1:
                x = th.relu(x)
        return x

    def head(self, params: Params, inputs: th.Tensor) -> th.Tensor:
        """:return: Logits ``(N, B, 9)`` or Gaussian means ``(N, B, 2)``"""
        return self._net(params, "pi_", inputs)

    def value(self, params: Params, inputs: th.Tensor) -> th.Tensor:
        """:return: The baseline ``V(s)``, shape ``(N, B)``"""
        return self._net(params, "vf_", inputs).squeeze(-1)

    def draw(self, params: Params, output: th.Tensor, noise: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        """
        Actions from the head's output and pre-drawn noise: inverse CDF of a uniform (softmax), ``mean + std * z``
        (Gaussian).

        :param output: Probabilities (softmax, not logits) or means, ``(N, B, out)``
        :param noise: ``(N, B, noise_dim)``
        :return: ``(action for the world, what log_prob needs)``: the move index twice (softmax), or
            ``(tanh(u), u)`` (Gaussian)
        """
        if self.discrete:
            index = categorical_draw(output, noise)
            return index, index
        u = output + params["log_std"].exp()[:, None, :] * noise
        return th.tanh(u), u

    def output(self, params: Params, inputs: th.Tensor) -> th.Tensor:
        """:return: Action probabilities (softmax) or Gaussian means, ``(N, B, out)``"""
        out = self.head(params, inputs)
        return softmax(out) if self.discrete else out

    def log_prob(self, params: Params, inputs: th.Tensor, taken: th.Tensor, head: th.Tensor | None = None) -> th.Tensor:
        """
        :param taken: Move indices ``(N, B)`` or pre-squash Gaussian draws ``u`` ``(N, B, 2)``
        :param head: :meth:`head` at ``inputs``, if the caller has it (computed otherwise)
        :return: ``log pi(a | s)`` with SB3's conventions (the squashing correction included), ``(N, B)``
        """
        out = self.head(params, inputs) if head is None else head
        if self.discrete:
            return log_softmax_at(out, taken)
        return squashed_log_prob(out, params["log_std"][:, None, :], taken)

    def log_prob_and_entropy(
        self, params: Params, inputs: th.Tensor, taken: th.Tensor, head: th.Tensor | None = None
    ) -> tuple[th.Tensor, th.Tensor]:
        """
        :meth:`log_prob` and the exact entropy of the softmax at the same inputs, from one pass through the head
        (PPO's entropy bonus). ``-(p * log p)`` from ``log_softmax`` keeps the gradient finite where a probability
        underflows to 0 (``torch.special.entr``, as :func:`~sb3_ppodice.common.distributions.categorical_entropy`
        uses, does not).

        :param head: :meth:`head` at ``inputs``, if the caller has it (computed otherwise)
        :return: ``(log pi(a | s), H(pi(. | s)))``, each ``(N, B)``
        """
        if not self.discrete:
            raise ValueError("the entropy bonus is implemented for the softmax policy only")
        out = self.head(params, inputs) if head is None else head
        log_p = th.log_softmax(out, dim=-1)
        return log_softmax_at(out, taken), -(log_p.exp() * log_p).sum(dim=-1)

    def entropy(self, params: Params, observation: th.Tensor) -> th.Tensor:
        """
        Entropy at one observation per agent: exact (softmax) or the 1000-bin discretised entropy summed over both
        action dimensions (:func:`~sb3_ppodice.common.distributions.discretized_gaussian_entropy`, squashed).

        :param observation: ``(N, 2)`` float32
        :return: ``(N,)`` float64, in nats (at most ``log 9`` or ``2 log 1000``)
        """
        with th.no_grad():
            out = self.head(params, self.inputs(observation[:, None, :]))[:, 0]
            if self.discrete:
                return categorical_entropy(out.to(th.float64))
            std = params["log_std"].exp().expand_as(out)
            return discretized_gaussian_entropy(out, std, -1.0, 1.0, n_bins=1000, squashed=True).sum(dim=-1)

    @property
    def max_entropy(self) -> float:
        """Entropy of the uniform policy: ``log 9`` or ``2 log 1000``"""
        return math.log(_N_MOVES) if self.discrete else _ACTION_DIM * math.log(1000)
