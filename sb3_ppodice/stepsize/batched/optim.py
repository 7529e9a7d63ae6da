"""
SGD, RMSprop and Adam vectorised over agents, each agent with its own step size.

The update rules are those of ``torch.optim``: SGD without momentum, Adam with ``betas=(0.9, 0.999)`` and SB3's
``eps=1e-5``, and RMSprop as the step-size study writes it, ``v <- v + beta (g^2 - v)``, ``theta <- theta - alpha g /
(sqrt(v) + eps)`` with ``v`` starting at 0 and no bias correction: torch's ``RMSprop(alpha=1 - beta, eps=eps)``. The
study's ``beta`` is 0.05 (:data:`STUDY_RMSPROP_BETA`, a first step of ``1 / sqrt(0.05)``, about 4.5 step sizes);
torch's default decay 0.99 is ``beta = 0.01`` (:data:`TORCH_RMSPROP_BETA`, a first step of 10), which version 0.1's
panels used. All agents of a batch take their steps together, so the step count (Adam's bias correction) is one
number.
"""

from collections.abc import Sequence

import torch as th

from sb3_ppodice.common.adam import adam_update_, bias_corrections
from sb3_ppodice.stepsize.batched.policies import Params
from sb3_ppodice.stepsize.reinforce import STUDY_RMSPROP_BETA

__all__ = [
    "OPTIMIZERS",
    "RMSPROP_EPS",
    "STUDY_RMSPROP_BETA",
    "TORCH_RMSPROP_BETA",
    "BatchedOptimizer",
    "clip_grad_norms",
    "torch_kwargs",
]

#: torch's default RMSprop rate (decay 0.99); the study's, :data:`STUDY_RMSPROP_BETA`, is REINFORCE's default
TORCH_RMSPROP_BETA = 0.01
RMSPROP_EPS = 1e-8

#: Optimiser name -> its ``torch.optim`` class and the keyword arguments the batched rule reproduces (RMSprop's
#: ``alpha`` comes from the panel's ``rmsprop_beta``: see :func:`torch_kwargs`)
OPTIMIZERS: dict[str, tuple[type[th.optim.Optimizer], dict[str, float]]] = {
    "sgd": (th.optim.SGD, {}),
    "rmsprop": (th.optim.RMSprop, {"eps": RMSPROP_EPS}),
    "adam": (th.optim.Adam, {"eps": 1e-5}),
}


def torch_kwargs(name: str, rmsprop_beta: float = STUDY_RMSPROP_BETA, rmsprop_eps: float = RMSPROP_EPS) -> dict[str, float]:
    """:return: The ``torch.optim`` keyword arguments of the batched rule ``name`` (RMSprop: ``alpha = 1 - beta``)"""
    if name == "rmsprop":
        return {"alpha": 1.0 - rmsprop_beta, "eps": rmsprop_eps}
    return dict(OPTIMIZERS[name][1])


_BETAS = (0.9, 0.999)


def _per_agent(values: th.Tensor, like: th.Tensor) -> th.Tensor:
    return values.view(-1, *([1] * (like.dim() - 1)))


def clip_grad_norms(grads: Params, max_norm: float) -> Params:
    """
    ``torch.nn.utils.clip_grad_norm_`` per agent: each agent's gradients scaled by ``max_norm / (norm + 1e-6)`` when
    that is below 1, the norm taken over all its parameters (summed one parameter at a time, in a fixed order).

    :param grads: ``(N, ...)`` gradients
    :return: The clipped gradients (new tensors)
    """
    squares = th.zeros(next(iter(grads.values())).shape[0])
    for g in grads.values():
        squares = squares + g.flatten(1).pow(2).sum(dim=1)
    scale = (max_norm / (squares.sqrt() + 1e-6)).clamp(max=1.0)
    return {key: g * _per_agent(scale, g) for key, g in grads.items()}


class BatchedOptimizer:
    """
    :param name: ``"sgd"``, ``"rmsprop"`` or ``"adam"``
    :param step_sizes: One step size per agent, ``(N,)`` float64
    :param params: The agents' parameters (``(N, ...)`` tensors); the state is created with the same shapes
    :param rmsprop_beta: RMSprop's ``beta`` in ``v <- v + beta (g^2 - v)``, in (0, 1]
    :param rmsprop_eps: RMSprop's ``eps`` in ``g / (sqrt(v) + eps)``, > 0
    """

    def __init__(
        self,
        name: str,
        step_sizes: th.Tensor,
        params: Params,
        rmsprop_beta: float = STUDY_RMSPROP_BETA,
        rmsprop_eps: float = RMSPROP_EPS,
    ) -> None:
        if name not in OPTIMIZERS:
            raise ValueError(f"optimizer {name!r} is not supported: use one of {tuple(OPTIMIZERS)}")
        if not 0 < rmsprop_beta <= 1:
            raise ValueError(f"rmsprop_beta={rmsprop_beta!r} must be in (0, 1]")
        if not rmsprop_eps > 0:
            raise ValueError(f"rmsprop_eps={rmsprop_eps!r} must be > 0")
        self.name = name
        self.rmsprop_beta = float(rmsprop_beta)
        self.rmsprop_eps = float(rmsprop_eps)
        self.step_sizes = step_sizes.to(th.float64)
        self.steps = 0
        self.agent_steps: th.Tensor | None = None  # per-agent step counts, once agents step separately
        self.state: dict[str, dict[str, th.Tensor]] = {}
        if name in ("rmsprop", "adam"):
            self.state["sq"] = {key: th.zeros_like(value) for key, value in params.items()}
        if name == "adam":
            self.state["avg"] = {key: th.zeros_like(value) for key, value in params.items()}

    def keep(self, rows: Sequence[int] | th.Tensor) -> None:
        """Keep only the agents ``rows`` (finished agents leave the batch)."""
        index = th.as_tensor(rows, dtype=th.int64)
        self.step_sizes = self.step_sizes[index]
        if self.agent_steps is not None:
            self.agent_steps = self.agent_steps[index]
        for buffers in self.state.values():
            for key in buffers:
                buffers[key] = buffers[key][index]

    def step(self, params: Params, grads: Params) -> None:
        """One update of every agent, in place (all agents have taken the same number of steps)."""
        if self.agent_steps is not None:
            raise RuntimeError("this optimiser has stepped agents separately: use step_rows")
        self.steps += 1
        self._update(params, grads, self.state, self.step_sizes, self.steps)

    def step_rows(self, params: Params, grads: Params, rows: th.Tensor | slice) -> None:
        """
        One update of the agents ``rows`` only (PPO's minibatches: agents with fewer steps have fewer minibatches),
        each with its own step count.

        :param rows: Agent indices, or a slice (then the update works on views, without copies)
        :param grads: Gradients of the agents ``rows``, ``(n_rows, ...)``
        """
        n_agents = len(self.step_sizes)
        if self.agent_steps is None:
            self.agent_steps = th.full((n_agents,), self.steps, dtype=th.int64)
        self.agent_steps[rows] += 1
        views = isinstance(rows, slice)
        sub = {key: value[rows] for key, value in params.items()}
        state = {name: {k: v[rows] for k, v in b.items()} for name, b in self.state.items()}
        self._update(sub, grads, state, self.step_sizes[rows], self.agent_steps[rows])
        if not views:
            assert isinstance(rows, th.Tensor)
            for key, value in sub.items():
                params[key].index_copy_(0, rows, value)
            for name, buffers in state.items():
                for key, value in buffers.items():
                    self.state[name][key].index_copy_(0, rows, value)

    def permute(self, order: th.Tensor) -> None:
        """Reorder the agents: agent ``i`` becomes agent ``order[i]``'s state."""
        self.keep(order)

    def _update(
        self,
        params: Params,
        grads: Params,
        state: dict[str, dict[str, th.Tensor]],
        step_sizes: th.Tensor,
        steps: int | th.Tensor,
    ) -> None:
        if self.name == "sgd":
            rate = step_sizes.to(th.float32)
            for key, param in params.items():
                param.sub_(_per_agent(rate, param) * grads[key])
            return
        if self.name == "rmsprop":
            alpha, eps = 1.0 - self.rmsprop_beta, self.rmsprop_eps  # torch's form of v <- v + beta (g^2 - v)
            rate = step_sizes.to(th.float32)
            for key, param in params.items():
                square = state["sq"][key]
                square.mul_(alpha).addcmul_(grads[key], grads[key], value=1 - alpha)
                param.sub_(_per_agent(rate, param) * (grads[key] / square.sqrt().add_(eps)))
            return
        eps = OPTIMIZERS["adam"][1]["eps"]
        correction1, correction2_sqrt = bias_corrections(steps if isinstance(steps, th.Tensor) else float(steps), _BETAS)
        rate = (step_sizes / correction1).to(th.float32)
        for key, param in params.items():
            correction = correction2_sqrt
            if isinstance(correction, th.Tensor):
                correction = _per_agent(correction.to(th.float32), param)
            adam_update_(
                param, grads[key], state["avg"][key], state["sq"][key], _per_agent(rate, param), correction, _BETAS, eps
            )
